"""`mail serve --max-batch`: concurrent real clients on loopback are answered in batches by the
reference policy's act_batch, and each gets exactly what the unbatched server gives it."""

import threading

import numpy as np
import pytest

pytest.importorskip("torch")

from mail_sdk import Frame, Observation, Provenance, make_policy  # noqa: E402
from mail_sdk.serving import ServedPolicy, serve  # noqa: E402
from mail_openpi.client import OpenPIPolicy  # noqa: E402

from mail_probe import ProbePolicy  # noqa: E402

N = 4  # concurrent clients (rollout workers)
INSTRUCTIONS = ["lift the red cube", "open the door", "put the can into its bin", ""]


def observations(policy, seed: int, n: int = 4) -> list[Observation]:
    """Client ``seed``'s episode: its own frames; from query 2 on, one camera (by seed) is lost."""
    rng = np.random.default_rng(seed)
    lost = policy.spec.cameras[seed % len(policy.spec.cameras)].name
    out = []
    for q in range(n):
        frames = {c.name: Frame.missing(c.name, step=8 * q) if c.name == lost and q >= 2 else
                  Frame(camera=c.name, pixels=rng.integers(0, 256, c.shape, dtype=np.uint8),
                        provenance=Provenance.CAMERA, step=8 * q) for c in policy.spec.cameras}
        out.append(Observation(frames=frames, proprio=rng.normal(size=9) * 0.1,
                               instruction=INSTRUCTIONS[seed], step=8 * q, query=q))
    return out


def clients_in_lockstep(port: int, episodes: list[list[Observation]]) -> list[list[np.ndarray]]:
    """N real openpi clients in threads, each its own episode (seed = its index), querying
    together (a barrier before every query), as lockstep rollout workers do."""
    got: list[list[np.ndarray]] = [[] for _ in episodes]
    errors: list[BaseException] = []
    barrier = threading.Barrier(len(episodes))

    def worker(i: int) -> None:
        try:
            with OpenPIPolicy(port=port, connect_timeout_s=10.0, timeout_s=60.0) as c:
                c.reset(i, episodes[i][0].instruction)
                for o in episodes[i]:
                    barrier.wait(timeout=60)
                    got[i].append(c.act(o).actions)
        except BaseException as e:  # noqa: BLE001 — re-raised in the test's thread
            errors.append(e)
            barrier.abort()

    threads = [threading.Thread(target=worker, args=(i,)) for i in range(len(episodes))]
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout=300)
    assert not errors, errors
    return got


def test_concurrent_clients_are_batched_and_get_the_unbatched_servers_chunks(manager):
    def factory():
        return make_policy("reference", checkpoint="mvft")

    first = factory()
    episodes = [observations(first, i) for i in range(N)]
    results = {}
    for max_batch in (1, N):
        server = serve(factory(), "openpi", port=0, name="reference", factory=factory,
                       sessions=N, max_batch=max_batch, max_wait_ms=200).start()
        try:
            results[max_batch] = clients_in_lockstep(server.address[1], episodes)
            batches = server.served.batcher.batches if max_batch > 1 else []
        finally:
            server.close()
    assert max(batches) > 1 and sum(batches) == N * len(episodes[0])  # really batched
    for i in range(N):
        assert all(np.array_equal(a, b) for a, b in zip(results[1][i], results[N][i])), i
    assert len({r[-1].tobytes() for r in results[N]}) == N  # every client its own episode


def test_max_batch_needs_a_batched_policy():
    with pytest.raises(ValueError, match=r"policy 'probe' cannot batch queries \(it does not "
                       r"implement mail_sdk.Batched's act_batch\); serve it with max_batch 1"):
        ServedPolicy(ProbePolicy(), name="probe", max_batch=4)
