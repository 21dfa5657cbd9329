"""A deterministic SDK policy whose chunk depends on everything it is given.

Pixels (per-camera channel means), availability, proprio, instruction, query index and a
seeded RNG all enter the chunk, so "same chunk bit for bit" through a wire protocol means
every input arrived intact and the server-side policy was reset with the same seed.
Masked cameras contribute nothing (supports_masks=True, eq. 11).

Run as a script to serve it: ``python mail_probe.py PROTOCOL`` prints
``serving probe over PROTOCOL on HOST:PORT`` (used by the killed-server tests).
"""

from __future__ import annotations

import contextlib
import os
import select
import subprocess
import sys
import time
import zlib

import numpy as np

from mail_sdk import ActionChunk, CameraSpec, Observation, PolicySpec, Role

CAMERAS = (CameraSpec(name="robot0_eye_in_hand", role=Role.WRIST, height=24, width=32),
           CameraSpec(name="agentview", role=Role.THIRD_PERSON, height=24, width=32),
           CameraSpec(name="sideview", role=Role.THIRD_PERSON, height=24, width=32))


class ProbePolicy:
    def __init__(self, horizon: int = 8, action_dim: int = 7, proprio_dim: int = 9,
                 fail_on_query: int | None = None):
        self.spec = PolicySpec(cameras=CAMERAS, action_dim=action_dim, horizon=horizon,
                               proprio_dim=proprio_dim, supports_masks=True)
        self.fail_on_query = fail_on_query
        n_in = 3 * len(CAMERAS) + len(CAMERAS) + proprio_dim + 2
        self._w = np.random.default_rng(1234).normal(size=(n_in, horizon * action_dim))
        self._rng = np.random.default_rng(0)
        self._instruction = ""
        self.resets: list[tuple[int, str]] = []

    def reset(self, seed: int, instruction: str) -> None:
        self._rng = np.random.default_rng([seed, zlib.crc32(instruction.encode())])
        self._instruction = instruction
        self.resets.append((seed, instruction))

    def act(self, observation: Observation) -> ActionChunk:
        if self.fail_on_query is not None and observation.query == self.fail_on_query:
            raise RuntimeError(f"probe policy fails on query {observation.query} as asked")
        feats = []
        for cam in CAMERAS:
            px = observation.frames[cam.name].pixels
            feats.extend((px.reshape(-1, 3).mean(0) / 255.0).tolist() if px is not None
                         else [0.0, 0.0, 0.0])
        feats.extend(float(observation.frames[c.name].available) for c in CAMERAS)
        feats.extend(observation.proprio.tolist())
        feats.extend([observation.query / 10.0,
                      zlib.crc32(observation.instruction.encode()) / 2**32])
        x = np.asarray(feats) @ self._w / 10.0
        noise = self._rng.normal(size=x.shape) * 0.05
        a = np.tanh(x + noise).reshape(self.spec.horizon, self.spec.action_dim)
        return ActionChunk(actions=a, metadata={"probe": {"query": observation.query}})


def episode_observations(seed: int, n: int = 5, lost: tuple[str, ...] = (), onset: int = 2):
    """``n`` observations; cameras in ``lost`` are missing from query ``onset`` on."""
    from mail_sdk import Frame, Provenance

    rng = np.random.default_rng(seed)
    out = []
    for q in range(n):
        frames = {}
        for cam in CAMERAS:
            if cam.name in lost and q >= onset:
                frames[cam.name] = Frame.missing(cam.name, step=8 * q)
            else:
                px = rng.integers(0, 256, cam.shape, dtype=np.uint8)
                frames[cam.name] = Frame(camera=cam.name, pixels=px,
                                         provenance=Provenance.CAMERA, step=8 * q)
        out.append(Observation(frames=frames, proprio=rng.normal(size=9),
                               instruction="lift the cube", step=8 * q, query=q))
    return out


def run_episode(policy, seed: int, observations) -> list[np.ndarray]:
    policy.reset(seed, observations[0].instruction)
    return [policy.act(o).actions for o in observations]


@contextlib.contextmanager
def spawned(argv: list[str], timeout_s: float = 60.0):
    """Start a server process that prints ``serving … on HOST:PORT``; yield (proc, port).

    The process is always killed on exit; waiting for its line is bounded by timeout_s.
    """
    proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env={**os.environ, "PYTHONUNBUFFERED": "1"})
    try:
        deadline = time.monotonic() + timeout_s
        line = ""
        while "serving" not in line:
            left = deadline - time.monotonic()
            ready, _, _ = select.select([proc.stdout], [], [], max(left, 0))
            if not ready or proc.poll() is not None and not ready:
                raise RuntimeError(f"server {argv} did not start within {timeout_s}s: "
                                   f"{proc.stderr.read() if proc.poll() is not None else ''}")
            line = proc.stdout.readline()
            if not line and proc.poll() is not None:
                raise RuntimeError(f"server {argv} exited {proc.returncode}: "
                                   f"{proc.stderr.read()}")
        yield proc, int(line.strip().rsplit(":", 1)[1])
    finally:
        if proc.poll() is None:
            proc.kill()
        proc.wait(timeout=10)
        proc.stdout.close()
        proc.stderr.close()


def spawn_probe(protocol: str):
    """A probe-policy server over ``protocol`` in a separate process."""
    return spawned([sys.executable, __file__, protocol])


if __name__ == "__main__":
    from mail_sdk.serving import serve

    protocol = sys.argv[1]
    server = serve(ProbePolicy(), protocol, port=0, name="probe")
    host, port = server.address
    print(f"serving probe over {protocol} on {host}:{port}", flush=True)
    server.serve_forever()


def bench_outcomes(arms_data: dict, tmp_path, *, suite: str = "toy", tasks=("reach",),
                   scenes: int = 3, cells=None, workers: int = 0):
    """Run MAIL-Bench for ``arms_data`` (a parsed arms file) in this process.

    Returns ``{arm: {key without arm: (record fields that are outcomes, actions)}}`` so
    arms can be compared rollout by rollout.
    """
    from mail_sdk.arms import check_arms, parse_arms
    from mail_sdk.bench.protocol import BenchConfig, run_bench
    from mail_sdk.bench.store import ResultsStore
    from mail_sdk.types import CELLS

    arms = parse_arms(arms_data)
    check_arms(arms)
    config = BenchConfig(suite=suite, tasks=tuple(tasks), scenes=scenes,
                         cells=CELLS if cells is None else cells, workers=workers)
    out: dict = {}
    tmp_path.mkdir(parents=True, exist_ok=True)
    with ResultsStore(tmp_path / "results.sqlite") as store:
        summary = run_bench(arms, store, config)
        for r in store.rollouts():
            fields = (r.status, r.success, r.steps, r.t_healthy, r.t_f, r.error)
            out.setdefault(r.arm, {})[r.key[1:]] = (fields, store.actions(r.key))
    return summary, out


def embedded_unavailable() -> str:
    """Why the embedded suite cannot run here ('' when it can): not registered, or its
    frozen scenes are not built (both owned by the simulation area)."""
    from mail_sdk.plugins import get_manager

    m = get_manager()
    if "embedded" not in m.registry("suites"):
        return "the embedded suite is not registered"
    store = getattr(m.make("suites", "embedded"), "store", None)
    if store is not None and hasattr(store, "exists") and not store.exists():
        return f"the embedded suite's frozen scenes are not built ({store.root})"
    return ""


def killed_server_run(protocol: str, tmp_path, client_config: dict):
    """Run 4 healthy toy rollouts against `mail serve toy-servo` and kill the server after
    the second. Returns (records sorted by scene, run summary)."""
    from mail_sdk.arms import parse_arms
    from mail_sdk.bench.protocol import BenchConfig, run_bench
    from mail_sdk.bench.store import ResultsStore

    argv = [sys.executable, "-m", "mail_sdk.cli", "serve", "toy-servo", "--protocol", protocol,
            "--port", "0"]
    with spawned(argv) as (proc, port):
        seen = []

        def kill_after_two(job, result):
            seen.append(job)
            if len(seen) == 2:
                proc.kill()
                proc.wait(10)

        arms = parse_arms({"arms": [{"name": "remote", "policy": {
            "name": protocol, "config": {"port": port, **client_config}}}]})
        with ResultsStore(tmp_path / "r.sqlite") as store:
            summary = run_bench(arms, store, BenchConfig(suite="toy", tasks=("reach",), scenes=4,
                                                         cells=(), workers=0),
                                on_result=kill_after_two)
            return sorted(store.rollouts(), key=lambda r: r.scene), summary


def embedded_in_process_and_remote(protocol: str, tmp_path) -> dict:
    """Healthy rollouts of the first embedded task with the reference policy (random init),
    in-process and through `mail serve` + the ``protocol`` adapter on loopback.

    Returns ``bench_outcomes``' ``{arm: {key: (fields, actions)}}`` for arms local / remote.
    """
    from mail_sdk import make_policy
    from mail_sdk.plugins import get_manager
    from mail_sdk.serving import serve

    task = get_manager().make("suites", "embedded").tasks[0].name
    server = serve(make_policy("reference"), protocol, port=0, name="reference").start()
    try:
        remote = {"name": protocol, "config": {"port": server.address[1]}}
        _, out = bench_outcomes({"arms": [
            {"name": "local", "policy": {"name": "reference"}},
            {"name": "remote", "policy": remote}]}, tmp_path, suite="embedded", tasks=(task,),
            scenes=1, cells=())
    finally:
        server.close()
    return out


def free_port() -> int:
    """A loopback port nothing listens on (bound, then released)."""
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def stream_until_refused(sock, header: bytes, total_mb: int = 32) -> tuple[int, bool]:
    """Send ``header`` (a frame declaring a huge payload), then up to ``total_mb`` MiB of
    payload; return (bytes sent, whether the server closed the connection on us).

    A server that refuses from the header closes at once (a few MiB of socket buffers get
    through); one that buffers the frame goes on reading (or stalls), never closes.
    """
    chunk, sent = b"\0" * (1 << 16), 0
    sock.settimeout(3)
    try:
        sock.sendall(header)
        while sent < total_mb << 20:
            sock.sendall(chunk)
            sent += len(chunk)
    except TimeoutError:
        return sent, False
    except OSError:  # reset / broken pipe: refused
        return sent, True
    return sent, False
