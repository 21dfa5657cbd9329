"""The Env and Suite protocols over a local socket: a simulator in its own Python environment.

robosuite 1.4 / 1.5.2 / RoboCasa's development line, numpy 1 / 2 cannot share one environment,
so a suite may run in a child process started with another interpreter (DESIGN.md "Every
simulator ... may live in its own Python environment"). The harness keeps calling the same
``Suite`` / ``Env`` protocols: ``RemoteSuite`` and the env proxies forward every call to
``python -m mail_sdk.envd`` in the child over a Unix domain socket.

Wire: 4-byte big-endian length + msgpack; numpy arrays travel as explicit (dtype, shape, bytes)
and pydantic models as their JSON dump — never pickle. Handshake: the child says its protocol
and SDK versions; the parent names the suite (and task); the child answers with the tasks, the
scenes and the scene-store digest, which the parent compares with what it expects.
Every call has a timeout; a child that hangs is killed, and a child that dies turns the call into
an ``EnvChildError`` naming pid, interpreter, call, step and exit code — the Worker records it as
an errored rollout and the next rollout gets a fresh child. One env per child process.
"""

from __future__ import annotations

import contextlib
import functools
import os
import shutil
import socket
import struct
import subprocess
import tempfile
import time
from pathlib import Path
from typing import Any, Callable, Iterator, Sequence

import msgpack
import numpy as np
from pydantic import BaseModel

from .plugins import PluginError
from .protocols import EnvSpec, Scene, TaskSpec

__all__ = ["PROTOCOL", "ENV_PYTHON", "IN_PROCESS", "EnvChildError", "RemoteSuite",
           "RemoteEnv", "env_python", "forward_command", "pack", "unpack", "Channel"]

PROTOCOL = 1
ENV_PYTHON = "MAIL_ENV_PYTHON"  # overrides the interpreter of every suite made in this process
IN_PROCESS = "in-process"  # ... or keeps every suite in this process (what the child itself runs)
SPLITS = ("bench", "train")
_HEADER = struct.Struct(">I")
_NUMERIC = "biufc"
_LAUNCH = ("import sys, runpy; del sys.path[0]; "
           "runpy.run_module('mail_sdk.envd', run_name='__main__', alter_sys=True)")


class EnvChildError(PluginError):
    """An env child could not start, speaks another version, hangs or died; the message names
    its interpreter (and pid) and what happened."""


@contextlib.contextmanager
def env_python(python: str | None) -> Iterator[None]:
    """Within the block, every suite made in this process and in the worker processes it
    starts runs in ``python`` (``--env-python``); ``None`` changes nothing."""
    if python is None:
        yield
        return
    old = os.environ.get(ENV_PYTHON)
    os.environ[ENV_PYTHON] = str(python)
    try:
        yield
    finally:
        if old is None:
            os.environ.pop(ENV_PYTHON, None)
        else:
            os.environ[ENV_PYTHON] = old


def forward_command(python: str, argv: Sequence[str]) -> int:
    """Run the ``mail`` command ``argv`` (less its ``--env-python``) in ``python``: for the
    commands that work on the simulator itself (``mail scenes``, ``mail check env``)."""
    import sys

    if not (os.path.isfile(python) and os.access(python, os.X_OK)):
        print(f"error: env python {python} does not exist or is not executable: build it with "
              "the suite's setup command (docs/simulator-environments.md)", file=sys.stderr)
        return 2
    rest, skip = [], False
    for a in argv:
        if skip:
            skip = False
        elif a == "--env-python":
            skip = True
        elif not a.startswith("--env-python="):
            rest.append(a)
    env = dict(os.environ, **{ENV_PYTHON: IN_PROCESS})
    return subprocess.run([python, "-m", "mail_sdk.cli", *rest], env=env).returncode


# -- codec -------------------------------------------------------------------------------

def _default(o: Any) -> Any:
    if isinstance(o, np.ndarray):
        if o.dtype.kind not in _NUMERIC:
            raise TypeError(f"only numeric arrays cross the env boundary, not dtype {o.dtype}")
        return {"__ndarray__": [o.dtype.str, list(o.shape), np.ascontiguousarray(o).tobytes()]}
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, BaseModel):
        return o.model_dump(mode="json")
    raise TypeError(f"cannot send {type(o).__name__} over the env boundary")


def _hook(d: dict) -> Any:
    if len(d) == 1 and "__ndarray__" in d:
        dtype, shape, data = d["__ndarray__"]
        if np.dtype(dtype).kind not in _NUMERIC:
            raise ValueError(f"refusing non-numeric array dtype {dtype!r}")
        return np.frombuffer(data, dtype=np.dtype(dtype)).reshape(shape).copy()
    return d


def pack(obj: Any) -> bytes:
    return msgpack.packb(obj, default=_default, use_bin_type=True)


def unpack(data: bytes) -> Any:
    return msgpack.unpackb(data, object_hook=_hook, raw=False, strict_map_key=False)


class Channel:
    """Length-prefixed msgpack messages over a connected stream socket."""

    def __init__(self, sock: socket.socket):
        self.sock = sock

    def send(self, obj: Any) -> None:
        body = pack(obj)
        self.sock.sendall(_HEADER.pack(len(body)) + body)

    def recv(self, timeout: float | None = None) -> Any:
        """The next message; ``EOFError`` when the peer is gone, ``TimeoutError`` on timeout."""
        self.sock.settimeout(timeout)
        (n,) = _HEADER.unpack(self._exactly(_HEADER.size))
        return unpack(self._exactly(n))

    def _exactly(self, n: int) -> bytes:
        buf = bytearray()
        while len(buf) < n:
            try:
                chunk = self.sock.recv(min(n - len(buf), 1 << 20))
            except socket.timeout:
                raise TimeoutError from None
            except (ConnectionError, OSError) as e:
                raise EOFError(str(e)) from None
            if not chunk:
                raise EOFError("connection closed")
            buf += chunk
        return bytes(buf)


# -- the child process -------------------------------------------------------------------

def _missing_hint(python: str, last: str, suite: str) -> str:
    if "No module named 'mail_sdk" in last:
        return (f"{python} has no mail_sdk (the SDK) installed: install it in that environment "
                f"(pip install -e <checkout>) or build it with its setup command")
    return f"{python} exited before the handshake serving suite {suite!r}"


class EnvChild:
    """One child process serving a suite (and optionally one env of it) over a Unix socket.

    Args:
        python: the child's interpreter.
        suite: the registered suite name the child makes (``make_suite(suite, **config)``).
        config: the suite's config.
        task: also make the env of this task (``None``: suite information only).
        start_timeout: seconds for the child to start and open the suite / env.
        call_timeout: seconds for each call.
    """

    def __init__(self, python: str, suite: str, config: dict, task: str | None, *,
                 start_timeout: float, call_timeout: float):
        self.python, self.suite, self.call_timeout = os.path.abspath(python), suite, call_timeout
        if not (os.path.isfile(self.python) and os.access(self.python, os.X_OK)):
            raise EnvChildError(f"env python {self.python} for suite {suite!r} does not exist or "
                                "is not executable: build it with the suite's setup command "
                                "(docs/simulator-environments.md) or pass another --env-python")
        self._dir = tempfile.mkdtemp(prefix="mail-envd-")
        path = os.path.join(self._dir, "s")
        self._listener = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        self._listener.bind(path)
        self._listener.listen(1)
        self._log = open(os.path.join(self._dir, "output"), "w+b")
        env = dict(os.environ, **{ENV_PYTHON: IN_PROCESS})
        # `-m` would put the working directory first on the child's path: the SDK and the
        # plugin must come from the child's own environment. Suite and task only name the
        # child in `ps`.
        self.proc = subprocess.Popen([self.python, "-c", _LAUNCH, path, suite,
                                      *([task] if task else [])],
                                     stdin=subprocess.DEVNULL, stdout=self._log,
                                     stderr=subprocess.STDOUT, env=env)
        self.pid = self.proc.pid
        self.channel: Channel | None = None
        self._closed = False
        try:
            self.info = self._handshake(config, task, start_timeout)
        except BaseException:
            self.close()
            raise

    @property
    def who(self) -> str:
        return f"env child (pid {self.pid}, {self.python})"

    def _last_line(self) -> str:
        """The child's last line of output (e.g. the exception that stopped it)."""
        try:
            self._log.flush()
            lines = Path(self._log.name).read_text(errors="replace").strip().splitlines()
        except OSError:
            return ""
        return lines[-1][-300:] if lines else ""

    def _handshake(self, config: dict, task: str | None, timeout: float) -> dict:
        deadline = time.monotonic() + timeout
        self._listener.settimeout(0.1)
        while True:
            if self.proc.poll() is not None:
                last = self._last_line()
                raise EnvChildError(f"{_missing_hint(self.python, last, self.suite)} (exit code "
                                    f"{self.proc.returncode}){': ' + last if last else ''}")
            if time.monotonic() > deadline:
                raise EnvChildError(f"{self.who} did not connect within {timeout:g} s")
            try:
                conn, _ = self._listener.accept()
                break
            except socket.timeout:
                continue
        self.channel = Channel(conn)
        hello = self._recv("the handshake", deadline - time.monotonic())
        if hello.get("protocol") != PROTOCOL or hello.get("sdk") != _sdk_version():
            raise EnvChildError(
                f"{self.who} speaks env protocol {hello.get('protocol')} of mail-sdk "
                f"{hello.get('sdk')}; this harness speaks protocol {PROTOCOL} of mail-sdk "
                f"{_sdk_version()}: reinstall the SDK in that environment from this checkout")
        self.channel.send({"suite": self.suite, "config": config, "task": task})
        reply = self._recv("opening the suite", max(0.1, deadline - time.monotonic()))
        if "error" in reply:
            raise EnvChildError(f"{self.who} cannot serve suite {self.suite!r}"
                                f"{f' task {task!r}' if task else ''}: {reply['error']}")
        return reply["ok"]

    def _recv(self, what: str, timeout: float, at: str = "") -> Any:
        try:
            return self.channel.recv(timeout)
        except TimeoutError:
            self.kill()
            raise EnvChildError(f"{self.who} did not answer {what} within {timeout:g} s{at}; "
                                "killed it") from None
        except EOFError:
            code = self._exit_code()
            # a child that exited by itself says why; one killed by a signal has nothing to say
            last = self._last_line() if code is not None and code > 0 else ""
            raise EnvChildError(f"{self.who} died during {what}{at}: exit code {code}"
                                f"{f' ({last})' if last else ''}") from None

    def _exit_code(self) -> int | None:
        try:
            return self.proc.wait(5)
        except subprocess.TimeoutExpired:
            self.kill()
            return self.proc.returncode

    def call(self, op: str, *args: Any, at: str = "") -> Any:
        if self.channel is None:
            raise EnvChildError(f"{self.who} is closed")
        try:
            self.channel.send({"op": op, "args": list(args)})
        except OSError:
            self._recv(op, 0.1, at)  # reports the death with its exit code
        reply = self._recv(op, self.call_timeout, at)
        if "error" in reply:
            raise EnvChildError(f"{op}{at} raised in {self.who}: {reply['error']}")
        return reply["ok"]

    def kill(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait()

    def close(self) -> None:
        """Ask the child to close its env and exit; kill it if it does not within 5 s."""
        if self._closed:
            return
        self._closed = True
        if self.channel is None:  # never connected: nothing to close gracefully
            self.kill()
        elif self.proc.poll() is None:
            try:
                self.channel.send({"op": "close", "args": []})
                self.channel.recv(5)
            except (OSError, EOFError, TimeoutError):
                pass
        try:
            self.proc.wait(5)
        except subprocess.TimeoutExpired:
            self.kill()
        for s in (self.channel.sock if self.channel else None, self._listener):
            if s is not None:
                s.close()
        self.channel = None
        self._log.close()
        shutil.rmtree(self._dir, ignore_errors=True)


def _sdk_version() -> str:
    from . import __version__

    return __version__


# -- the proxies ---------------------------------------------------------------------------

class RemoteSuite:
    """A Suite served by a child process started with ``python``.

    Its tasks, scenes and scene-store digest are read once at the handshake (the child that
    served them exits); ``make_env(task)`` starts one child per env.

    Args:
        name: the suite's registered name (made in the child by that name).
        python: the child's interpreter.
        config: the suite's config (validated in the child).
        expect_digest: the scene-store digest the harness expects (``None``: not checked).
        start_timeout: seconds for a child to start and open the suite / env (default:
            $MAIL_ENV_START_TIMEOUT, else 300).
        call_timeout: seconds for each env call (default: $MAIL_ENV_CALL_TIMEOUT, else 120).
    """

    def __init__(self, name: str, python: str, config: dict | None = None, *,
                 expect_digest: str | None = None, start_timeout: float | None = None,
                 call_timeout: float | None = None):
        self.python, self.config = str(python), dict(config or {})
        self.start_timeout = start_timeout or float(os.environ.get("MAIL_ENV_START_TIMEOUT", 300))
        self.call_timeout = call_timeout or float(os.environ.get("MAIL_ENV_CALL_TIMEOUT", 120))
        child = self._child(name, None)
        try:
            info = child.info
        finally:
            child.close()
        self.name: str = info["name"]
        self.tasks = tuple(TaskSpec.model_validate(t) for t in info["tasks"])
        self._scenes = {(t, s): [Scene.model_validate(x) for x in xs]
                        for t, by in info["scenes"].items() for s, xs in by.items()}
        self._digest: str = info["scene_digest"]
        self._registered = name
        if expect_digest is not None and expect_digest != self._digest:
            raise EnvChildError(
                f"suite {name!r} in {self.python} serves frozen scenes with store digest "
                f"{self._digest[:16] or '(no store)'}, but this harness expects "
                f"{expect_digest[:16] or '(no store)'}: the two environments hold different "
                "scenes; reinstall the suite's plugin there from this checkout")

    def _child(self, name: str, task: str | None) -> EnvChild:
        return EnvChild(self.python, name, self.config, task, start_timeout=self.start_timeout,
                        call_timeout=self.call_timeout)

    def scenes(self, task: str, split: str = "bench") -> list[Scene]:
        try:
            return list(self._scenes[(task, split)])
        except KeyError:
            raise EnvChildError(f"suite {self.name!r} ({self.python}) has no {split} scenes of "
                                f"task {task!r}; tasks: {', '.join(t.name for t in self.tasks)}"
                                ) from None

    def scene_digest(self) -> str:
        return self._digest

    def make_env(self, task: str) -> "RemoteEnv":
        child = self._child(self._registered, task)
        info = child.info
        if info["scene_digest"] != self._digest:
            child.close()
            raise EnvChildError(f"{child.who}: the scene store of suite {self.name!r} changed "
                                "while the run was starting (digest "
                                f"{info['scene_digest'][:16]} vs {self._digest[:16]})")
        cls = _proxy(bool(info["forkable"]), bool(info["instructed"]),
                     bool(info["named_proprio"]))
        return cls(child, EnvSpec.model_validate(info["spec"]), task)


class RemoteEnv:
    """An Env whose simulator runs in a child process (see ``RemoteSuite.make_env``).

    Only what the engine asks crosses the boundary: ``render(cameras)`` renders those cameras
    in the child and nothing else, so render-on-query and the leakage guard hold there too.
    """

    def __init__(self, child: EnvChild, spec: EnvSpec, task: str):
        self.child, self.spec, self.task = child, spec, task
        self.pid = child.pid
        self._step = 0

    def _call(self, op: str, *args: Any) -> Any:
        return self.child.call(op, *args, at=f" at step {self._step}")

    def reset(self, scene: Scene) -> None:
        self._step = 0
        self._call("reset", scene)

    def step(self, action: np.ndarray) -> None:
        self._call("step", np.asarray(action))
        self._step += 1

    def proprio(self) -> np.ndarray:
        return self._call("proprio")

    def render(self, cameras: Sequence[str]) -> dict[str, np.ndarray]:
        return self._call("render", list(cameras))

    def success(self) -> bool:
        return bool(self._call("success"))

    def state_digest(self) -> str:
        return self._call("state_digest")

    def close(self) -> None:
        self.child.close()


class _Forkable:
    """Snapshot / restore, present only when the child's env is Forkable."""

    def snapshot(self) -> bytes:
        return self._call("snapshot")

    def restore(self, snapshot: bytes) -> None:
        self._call("restore", snapshot)


class _Instructed:
    """The scene's own instruction, present only when the child's env is Instructed."""

    def instruction(self) -> str:
        return self._call("instruction")


class _NamedProprio:
    """Proprio by named parts, present only when the child's env is NamedProprio."""

    def proprio_of(self, parts: Sequence[str]) -> np.ndarray:
        return self._call("proprio_of", list(parts))


@functools.cache
def _proxy(*flags: bool) -> type:
    """The RemoteEnv class with exactly the optional protocols the child's env declares."""
    mixins = tuple(m for m, on in zip((_Forkable, _Instructed, _NamedProprio), flags) if on)
    return type("RemoteEnv" + "".join(m.__name__[1:] for m in mixins), mixins + (RemoteEnv,),
                {"__module__": __name__})


def serve_ops(env: Any) -> dict[str, Callable[..., Any]]:
    """The calls a child answers for ``env`` (mail_sdk.envd); nothing else can be invoked."""
    from .protocols import Forkable, Instructed, NamedProprio

    ops: dict[str, Callable[..., Any]] = {
        "reset": lambda scene: env.reset(Scene.model_validate(scene)),
        "step": env.step,
        "proprio": lambda: np.asarray(env.proprio()),
        "render": lambda cameras: {k: np.asarray(v) for k, v in env.render(cameras).items()},
        "success": lambda: bool(env.success()),
        "state_digest": lambda: str(env.state_digest()),
    }
    if isinstance(env, Forkable):
        ops["snapshot"] = lambda: bytes(env.snapshot())
        ops["restore"] = env.restore
    if isinstance(env, Instructed):
        ops["instruction"] = lambda: str(env.instruction())
    if isinstance(env, NamedProprio):
        ops["proprio_of"] = lambda parts: np.asarray(env.proprio_of(parts))
    return ops


def suite_info(suite: Any) -> dict:
    """What the handshake reports about a suite: tasks, scenes of both splits, store digest."""
    from .protocols import SceneStored

    scenes: dict[str, dict[str, list]] = {}
    for t in suite.tasks:
        for split in SPLITS:
            try:
                scenes.setdefault(t.name, {})[split] = suite.scenes(t.name, split)
            except Exception:  # noqa: BLE001 — a suite without this split
                continue
    return {"name": suite.name, "tasks": list(suite.tasks), "scenes": scenes,
            "scene_digest": suite.scene_digest() if isinstance(suite, SceneStored) else ""}
