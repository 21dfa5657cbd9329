"""The reference policy masks missing cameras exactly as App. B / eq. 11 says."""

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from mail_sdk import Frame, Observation, Provenance, Role, make_policy  # noqa: E402
from mail_sdk.check import check_policy  # noqa: E402
from mail_reference.config import ModelConfig  # noqa: E402
from mail_reference.model import ReferenceVLA  # noqa: E402
from mail_reference.preprocess import downsample, instruction_tokens  # noqa: E402


def _obs(policy, rng, missing=(), override=None):
    frames = {}
    for c in policy.spec.cameras:
        if c.name in missing:
            frames[c.name] = Frame.missing(c.name, step=0)
        else:
            px = (override or {}).get(c.name)
            px = rng.integers(0, 256, c.shape, dtype=np.uint8) if px is None else px
            frames[c.name] = Frame(camera=c.name, pixels=px, provenance=Provenance.CAMERA, step=0)
    return Observation(frames=frames, proprio=rng.normal(size=9) * 0.1,
                       instruction="lift the cube", step=0, query=0)


@pytest.fixture
def policy(manager):
    p = make_policy("reference", seed=3)
    p.reset(0, "lift the red cube")
    return p


def test_registered_and_passes_the_checker(policy):
    results = check_policy(policy)
    assert all(r.ok for r in results), [(r.name, r.message) for r in results if not r.ok]
    assert policy.spec.supports_masks and policy.spec.horizon == 16


def test_masked_camera_pixels_cannot_change_actions_model_level():
    # eq. 11 through the attention mask alone: feed *different non-zero* pixels into the masked
    # slot (bypassing the zero placeholder) and demand bit-identical chunks.
    torch.manual_seed(0)
    cfg = ModelConfig()
    m = ReferenceVLA(cfg).eval()
    g = torch.Generator().manual_seed(1)
    b, c = 4, len(cfg.cameras)
    imgs = torch.rand(b, c, 3, 64, 64, generator=g)
    proprio, words = torch.randn(b, 9, generator=g), torch.randint(0, 512, (b, 16), generator=g)
    for masked in ([0], [1], [2], [1, 2], [0, 1, 2]):
        avail = torch.ones(b, c)
        avail[:, masked] = 0
        other = imgs.clone()
        other[:, masked] = torch.rand(b, len(masked), 3, 64, 64, generator=g) * 5.0
        with torch.no_grad():
            a1, a2 = m(imgs, avail, proprio, words), m(other, avail, proprio, words)
        assert torch.isfinite(a1).all()  # all cameras masked: fixed tokens keep rows finite
        assert torch.equal(a1, a2), masked
        # ... and an *available* camera's pixels do matter (the test can fail).
        if len(masked) < c:
            free = [i for i in range(c) if i not in masked][0]
            third = imgs.clone()
            third[:, free] = 1.0 - third[:, free]
            with torch.no_grad():
                assert not torch.equal(a1, m(third, avail, proprio, words))


def test_masked_pixels_do_not_leak_through_batch_neighbours():
    # No batch-level statistics: sample 0's chunk is the same whatever sample 1 shows.
    torch.manual_seed(0)
    m = ReferenceVLA(ModelConfig()).eval()
    g = torch.Generator().manual_seed(2)
    imgs = torch.rand(2, 3, 3, 64, 64, generator=g)
    avail, proprio = torch.ones(2, 3), torch.randn(2, 9, generator=g)
    words = torch.randint(0, 512, (2, 16), generator=g)
    with torch.no_grad():
        a = m(imgs, avail, proprio, words)[0]
        imgs[1] = torch.rand(3, 3, 64, 64, generator=g)
        b = m(imgs, avail, proprio, words)[0]
    assert torch.allclose(a, b, atol=1e-6)


def test_policy_missing_camera_bit_identical_across_history(policy):
    # Policy level, as MAIL serves it: the lost camera showed black, white or noise before.
    rng = np.random.default_rng(0)
    for cam in policy.spec.cameras:
        ref = None
        for fill in (0, 255, None):
            r = np.random.default_rng(9)
            px = None if fill is None else np.full(cam.shape, fill, np.uint8)
            policy.act(_obs(policy, r, override={cam.name: px} if px is not None else None))
            chunk = policy.act(_obs(policy, np.random.default_rng(10), missing={cam.name}))
            if ref is None:
                ref = chunk.actions
            assert np.array_equal(ref, chunk.actions), cam.name
    healthy = policy.act(_obs(policy, rng))
    assert healthy.actions.shape == (16, 7) and np.abs(healthy.actions).max() <= 1.0


def test_roles_and_declared_cameras(policy):
    roles = [c.role for c in policy.spec.cameras]
    assert roles.count(Role.WRIST) == 1 and roles.count(Role.THIRD_PERSON) >= 1
    assert all(c.height == 128 for c in policy.spec.cameras)


def test_missing_frame_for_declared_camera_is_named(policy):
    obs = _obs(policy, np.random.default_rng(0))
    frames = dict(obs.frames)
    name = policy.spec.cameras[0].name
    del frames[name]
    bad = Observation(frames=frames, proprio=obs.proprio, instruction="x", step=0, query=0)
    with pytest.raises(ValueError, match=f"no frame for declared camera '{name}'"):
        policy.act(bad)


def test_unknown_checkpoint_says_what_is_shipped(manager):
    from mail_reference import resolve_checkpoint
    with pytest.raises(FileNotFoundError, match="reference checkpoint 'nope'"):
        resolve_checkpoint("nope")


def test_downsample_is_block_mean_and_tokens_are_stable():
    img = np.zeros((128, 128, 3), np.uint8)
    img[0, 0], img[0, 1], img[1, 0], img[1, 1] = 1, 2, 3, 4  # mean 2.5 → rounds half up to 3
    small = downsample(img, 64)
    assert small.shape == (64, 64, 3) and small[0, 0, 0] == 3 and small[1, 1, 0] == 0
    with pytest.raises(ValueError, match="not an integer multiple"):
        downsample(np.zeros((100, 100, 3), np.uint8), 64)
    t = instruction_tokens("Lift the cube", 512)
    assert np.array_equal(t, instruction_tokens("lift THE cube!", 512)) and (t[3:] == -1).all()


@pytest.mark.parametrize("shape,size", [((128, 128, 3), 64), ((256, 256, 3), 64),
                                        ((96, 128, 3), 32), ((512, 512, 3), 16)])
def test_downsample_equals_the_block_mean_rounded_half_up(shape, size):
    """Every pixel is round-half-up of its block's mean, whatever the factors (2×2 … 32×32,
    the last beyond 16-bit sums) — the recorder and the policy must agree bit for bit."""
    rng = np.random.default_rng(size)
    for img in (rng.integers(0, 256, shape, dtype=np.uint8), np.full(shape, 255, np.uint8)):
        fh, fw = shape[0] // size, shape[1] // size
        blocks = img.reshape(size, fh, size, fw, 3).astype(np.float64)
        want = np.floor(blocks.mean(axis=(1, 3)) + 0.5).astype(np.uint8)
        assert np.array_equal(downsample(img, size), want)


def test_act_batch_equals_each_rollouts_own_act_bit_for_bit(manager):
    """mail_sdk.Batched: queries of several rollouts (own instance: seed, instruction; own
    cameras lost) in batches of any size and order give each rollout's unbatched chunks."""
    from mail_sdk import Batched

    policies = [make_policy("reference", checkpoint="mvft") for _ in range(4)]
    assert isinstance(policies[0], Batched)
    for i, (p, words) in enumerate(zip(policies, ["lift the red cube", "open the door", "",
                                                  "stack the red cube on the green cube"])):
        p.reset(i, words)
    rng = np.random.default_rng(5)
    lost = [(), ("robot0_eye_in_hand",), ("agentview", "sideview"),
            tuple(c.name for c in policies[0].spec.cameras)]
    queries = [(policies[j % 4], _obs(policies[0], rng, missing=lost[(j // 4) % 4]))
               for j in range(16)]
    alone = [p.act(o).actions for p, o in queries]
    assert len({a.tobytes() for a in alone}) == 16  # every input reaches the chunk
    for idx in (range(16), range(15, -1, -1), range(3, 8), [9]):
        got = policies[2].act_batch([queries[j] for j in idx])
        assert all(np.array_equal(g.actions, alone[j]) for g, j in zip(got, idx))


def test_act_batch_refuses_an_instance_of_other_weights(manager):
    a = make_policy("reference", checkpoint="mvft")
    b = make_policy("reference", checkpoint="base")
    obs = _obs(a, np.random.default_rng(0))
    with pytest.raises(ValueError, match=r"batch item 1 is a policy with other weights"):
        a.act_batch([(a, obs), (b, obs)])


def test_fork_restores_the_episode_and_refuses_foreign_bytes(policy):
    # Forkable (mail_sdk.bench.forks): seed and instruction tokens are the episode's state.
    rng = np.random.default_rng(4)
    obs = _obs(policy, rng)
    blob = policy.snapshot()
    want = policy.act(obs).actions
    policy.reset(99, "open the door")
    other = policy.act(obs).actions
    policy.restore(blob)
    assert np.array_equal(policy.act(obs).actions, want) and not np.array_equal(other, want)
    with pytest.raises(ValueError, match="reference policy: not a snapshot of this policy"):
        policy.restore(b"\x00garbage")
