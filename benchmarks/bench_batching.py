"""Queries/s of the reference policy vs batch size: in-process, and through `mail serve`.

    python benchmarks/bench_batching.py [--checkpoint mvft] [--clients 16] [--queries 4]

1. In-process: batch 1 is the plain ``act`` call, one rollout after another; batch b is one
   ``act_batch`` call (mail_sdk.Batched) over b rollouts, each with its own policy instance
   (seed, instruction) and frames. Interleaved repeats, best of each (shared machine).
   The chunks are checked equal to the unbatched ones, bit for bit.
2. Through ``mail serve --protocol openpi``: ``--clients`` real openpi clients (threads of this
   process, one policy session each) query in lockstep, as rollout workers do; the server
   runs with ``--max-batch 1`` and then ``--max-batch <clients>``.

Last line: ``batching: N.NN× queries/s at batch 16 vs 1`` (in-process, the reference policy).
"""

from __future__ import annotations

import argparse
import os
import select
import subprocess
import sys
import tempfile
import threading
import time

import numpy as np

from mail_sdk import Frame, Observation, Provenance, make_policy

INSTRUCTIONS = ["lift the red cube", "open the door", "put the can into its bin",
                "stack the red cube on the green cube"]


def observation(policy, rng, q: int, i: int) -> Observation:
    frames = {c.name: Frame(camera=c.name, pixels=rng.integers(0, 256, c.shape, dtype=np.uint8),
                            provenance=Provenance.CAMERA, step=8 * q)
              for c in policy.spec.cameras}
    return Observation(frames=frames, proprio=rng.normal(size=9) * 0.1,
                       instruction=INSTRUCTIONS[i % 4], step=8 * q, query=q)


def in_process(checkpoint: str, sizes: list[int], repeats: int) -> dict[int, float]:
    n = max(sizes)
    policies = [make_policy("reference", checkpoint=checkpoint) for _ in range(n)]
    rng = np.random.default_rng(0)
    for i, p in enumerate(policies):
        p.reset(i, INSTRUCTIONS[i % 4])
    queries = [(p, observation(p, rng, 0, i)) for i, p in enumerate(policies)]
    alone = [p.act(o).actions for p, o in queries]
    best = {b: float("inf") for b in sizes}
    for _ in range(repeats):
        for b in sizes:
            t0 = time.perf_counter()
            if b == 1:
                got = [p.act(o) for p, o in queries]
            else:
                got = [c for k in range(0, n, b) for c in policies[0].act_batch(queries[k:k + b])]
            best[b] = min(best[b], time.perf_counter() - t0)
            assert all(np.array_equal(c.actions, a) for c, a in zip(got, alone)), b
    return {b: n / best[b] for b in sizes}


def arithmetic(checkpoint: str, n: int, repeats: int) -> float:
    """Seconds per sample of the model's forward pass alone (per-sample, as ``act_batch``
    runs it) at batch ``n``: the part of a query that batching cannot remove on a CPU."""
    import torch

    from mail_reference.policy import MAX_WORDS, batch_inputs

    p = make_policy("reference", checkpoint=checkpoint)
    mc, rng = p.model.cfg, np.random.default_rng(2)
    s, c = mc.image_size, len(mc.cameras)
    x = batch_inputs(rng.integers(0, 256, (n, c, s, s, 3), dtype=np.uint8), np.ones((n, c), bool),
                     rng.normal(size=(n, mc.proprio_dim)), np.zeros((n, MAX_WORDS), np.int64))
    best = float("inf")
    with torch.inference_mode():
        for _ in range(max(repeats, 5)):
            t0 = time.perf_counter()
            p.model(*x, per_sample=True)
            best = min(best, time.perf_counter() - t0)
    return best / n


def through_serve(checkpoint: str, clients: int, queries: int, max_batch: int) -> float:
    from mail_openpi.client import OpenPIPolicy

    with tempfile.NamedTemporaryFile("w", suffix=".yaml", delete=False) as f:
        f.write(f"checkpoint: {checkpoint}\n")
    argv = [sys.executable, "-m", "mail_sdk.cli", "serve", "reference", "--protocol", "openpi",
            "--port", "0", "--config", f.name, "--sessions", str(clients),
            "--max-batch", str(max_batch), "--max-wait-ms", "50"]
    proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True,
                            env={**os.environ, "PYTHONUNBUFFERED": "1"})
    try:
        line = ""
        while "serving" not in line:
            if not select.select([proc.stdout], [], [], 120)[0] or proc.poll() is not None:
                raise RuntimeError(f"`{' '.join(argv)}` did not start")
            line = proc.stdout.readline()
        port = int(line.strip().rsplit(":", 1)[1])
        conns = [OpenPIPolicy(port=port, timeout_s=120.0) for _ in range(clients)]
        spec = conns[0].spec
        rng = np.random.default_rng(1)
        episodes = [[observation(conns[0], rng, q, i) for q in range(queries + 1)]
                    for i in range(clients)]
        barrier = threading.Barrier(clients + 1)
        errors: list[BaseException] = []

        def worker(i: int) -> None:
            try:
                c = conns[i]
                c.reset(i, INSTRUCTIONS[i % 4])
                c.act(episodes[i][0])  # warm-up query (instances made, first batch)
                barrier.wait()
                for o in episodes[i][1:]:
                    c.act(o)
                barrier.wait()
            except BaseException as e:  # noqa: BLE001
                errors.append(e)
                barrier.abort()

        threads = [threading.Thread(target=worker, args=(i,)) for i in range(clients)]
        for t in threads:
            t.start()
        barrier.wait()
        t0 = time.perf_counter()
        barrier.wait()
        dt = time.perf_counter() - t0
        for t in threads:
            t.join()
        for c in conns:
            c.close()
        if errors:
            raise errors[0]
        assert spec.horizon > 0
        return clients * queries / dt
    finally:
        proc.terminate()
        proc.wait(timeout=30)
        os.unlink(f.name)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--checkpoint", default="mvft")
    ap.add_argument("--clients", type=int, default=16)
    ap.add_argument("--queries", type=int, default=4, help="timed queries per client")
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    sizes = [1, 2, 4, 8, 16]
    qps = in_process(args.checkpoint, sizes, args.repeats)
    print(f"1. in-process, reference policy ({args.checkpoint}, 1 torch thread), chunks "
          "bit-identical to unbatched act:")
    for b in sizes:
        print(f"   batch {b:2d}: {qps[b]:7.1f} queries/s  ({qps[b] / qps[1]:.2f}× batch 1)")
    floor = arithmetic(args.checkpoint, max(sizes), args.repeats)
    print(f"   the forward pass alone at batch {max(sizes)}: {floor * 1e3:.2f} ms per query, "
          f"{floor * qps[1]:.0%} of a batch-1 query: batching can reach at most "
          f"{1 / (floor * qps[1]):.2f}× on this CPU")
    served = {mb: through_serve(args.checkpoint, args.clients, args.queries, mb)
              for mb in (1, args.clients)}
    print(f"2. mail serve --protocol openpi, {args.clients} concurrent clients in lockstep: "
          f"--max-batch 1 {served[1]:.1f} queries/s, --max-batch {args.clients} "
          f"{served[args.clients]:.1f} queries/s  ({served[args.clients] / served[1]:.2f}×)")
    print(f"batching: {qps[16] / qps[1]:.2f}× queries/s at batch 16 vs 1")


if __name__ == "__main__":
    main()
