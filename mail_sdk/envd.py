"""``python -m mail_sdk.envd SOCKET``: serve one suite (and one env of it) to the harness.

Started by ``mail_sdk.remote_env.EnvChild`` with the simulator's own interpreter; connects to
the parent's Unix socket, says its versions, makes the suite by its registered name in this
process (``make_suite``), then answers the env calls of ``remote_env.serve_ops`` until
``close`` or until the parent goes away. A call that raises is answered with the error and the
child keeps serving; only the parent decides to stop it.
"""

from __future__ import annotations

import os
import socket
import sys
import threading
import time


def _error(e: BaseException) -> str:
    return f"{type(e).__name__}: {e}"


def serve(path: str) -> int:
    from . import __version__
    from .plugins import make_suite
    from .remote_env import IN_PROCESS, ENV_PYTHON, PROTOCOL, Channel, serve_ops, suite_info

    os.environ[ENV_PYTHON] = IN_PROCESS  # the suite is made here, never forwarded again
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    sock.connect(path)
    ch = Channel(sock)
    ch.send({"protocol": PROTOCOL, "sdk": __version__, "python": sys.executable,
             "pid": os.getpid()})
    try:
        req = ch.recv()
    except EOFError:  # the parent refused the handshake
        return 0
    env = None
    try:
        suite = make_suite(req["suite"], **req["config"])
        info = suite_info(suite)
        if req["task"] is not None:
            env = suite.make_env(req["task"])
            from .protocols import Forkable, Instructed, NamedProprio

            info.update(spec=env.spec, forkable=isinstance(env, Forkable),
                        instructed=isinstance(env, Instructed),
                        named_proprio=isinstance(env, NamedProprio))
    except Exception as e:  # noqa: BLE001 — reported to the parent, which names this python
        ch.send({"error": _error(e)})
        return 1
    ch.send({"ok": info})
    ops = serve_ops(env) if env is not None else {}
    try:
        while True:
            try:
                msg = ch.recv()
            except EOFError:
                break
            op = msg.get("op")
            if op == "close":
                ch.send({"ok": None})
                break
            fn = ops.get(op)
            if fn is None:
                ch.send({"error": f"unknown call {op!r}; this env serves {sorted(ops)}"})
                continue
            try:
                ch.send({"ok": fn(*msg.get("args", ()))})
            except Exception as e:  # noqa: BLE001
                ch.send({"error": _error(e)})
    finally:
        if env is not None:
            env.close()
    return 0


def _orphan_watchdog() -> None:
    """Exit when the parent is gone (killed with -9), like the pool workers do."""
    parent = os.getppid()

    def watch() -> None:
        while True:
            time.sleep(0.5)
            if os.getppid() != parent:
                os._exit(1)

    threading.Thread(target=watch, daemon=True).start()


if __name__ == "__main__":
    _orphan_watchdog()
    sys.exit(serve(sys.argv[1]))
