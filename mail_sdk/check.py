"""``mail check``: small named checks that tell a plugin author exactly what is wrong.

Like gymnasium's ``check_env``: each ``check_*`` raises ``CheckFailed`` with a precise message;
``check_policy`` runs them in sequence and reports every result; ``check_suite`` checks a
policy's cameras (names, roles, sizes), action and proprio against every task of a suite, on
one real rendered observation per task.

What these checks cannot see is *which* view a camera slot received: two cameras of the same
role swapped pass them all. ``mail_sdk.tap`` records what an adapter actually received.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Iterable, Mapping

import numpy as np

from .errors import MailError
from .protocols import (
    Env,
    EnvSpec,
    Forkable,
    NamedProprio,
    Gate,
    Policy,
    PolicySpec,
    Prediction,
    Predictor,
    Scene,
    Suite,
    TaskSpec,
    Verdict,
    members,
)
from .types import ActionChunk, CameraSpec, Frame, Observation, Provenance, Role

INSTRUCTION = "pick up the object"


class CheckFailed(MailError, AssertionError):
    pass


@dataclass
class CheckResult:
    name: str
    ok: bool
    message: str = ""


def _image(spec: CameraSpec, seed: int) -> np.ndarray:
    return np.random.default_rng(seed).integers(0, 256, spec.shape, dtype=np.uint8)


def make_observation(cameras: Iterable[CameraSpec], proprio_dim: int, *, missing=(),
                     seed: int = 0, query: int = 0, overrides=None) -> Observation:
    """A synthetic observation: random pixels per camera, cameras in ``missing`` absent."""
    overrides = overrides or {}
    frames = {}
    for i, c in enumerate(cameras):
        if c.name in missing:
            frames[c.name] = Frame.missing(c.name, step=8 * query)
        else:
            px = overrides.get(c.name, _image(c, seed * 100 + i))
            frames[c.name] = Frame(camera=c.name, pixels=px, provenance=Provenance.CAMERA,
                                   step=8 * query)
    proprio = np.random.default_rng(seed).normal(size=proprio_dim) * 0.1
    return Observation(frames=frames, proprio=proprio, instruction=INSTRUCTION,
                       step=8 * query, query=query)


# -- policy checks ---------------------------------------------------------------------------

def check_policy_spec(policy) -> None:
    if not isinstance(policy, Policy):
        missing = [a for a in ("spec", "reset", "act") if not hasattr(policy, a)]
        raise CheckFailed(f"{type(policy).__name__} is not a Policy: missing {missing}")
    if not isinstance(policy.spec, PolicySpec):
        raise CheckFailed(f"policy.spec must be a PolicySpec, got {type(policy.spec).__name__}")
    names = [c.name for c in policy.spec.cameras]
    if not names:
        raise CheckFailed("policy.spec.cameras is empty: a VLA policy declares its cameras")
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise CheckFailed(f"policy.spec.cameras names cameras more than once: {dup}")


def _act(policy, obs: Observation, what: str) -> ActionChunk:
    try:
        chunk = policy.act(obs)
    except Exception as e:  # noqa: BLE001
        raise CheckFailed(f"act() raised on {what}: {type(e).__name__}: {e}") from e
    if not isinstance(chunk, ActionChunk):
        raise CheckFailed(f"act() on {what} returned {type(chunk).__name__}, not ActionChunk")
    want = (policy.spec.horizon, policy.spec.action_dim)
    if chunk.actions.shape != want:
        raise CheckFailed(f"act() on {what} returned shape {chunk.actions.shape}; "
                          f"spec declares (horizon, action_dim) = {want}")
    return chunk


def _episode(policy, missing=(), seed=0, overrides=None, warmup=None) -> ActionChunk:
    s = policy.spec
    pd = s.proprio_dim or 9
    try:
        policy.reset(seed, INSTRUCTION)
    except Exception as e:  # noqa: BLE001
        raise CheckFailed(f"reset(seed={seed}) raised: {type(e).__name__}: {e}") from e
    q = 0
    if warmup is not None:
        _act(policy, make_observation(s.cameras, pd, overrides=warmup), "a healthy observation")
        q = 1
    what = f"an observation with {sorted(missing)} missing" if missing else "a healthy observation"
    return _act(policy, make_observation(s.cameras, pd, missing=missing, query=q,
                                         overrides=overrides), what)


def check_healthy(policy) -> None:
    _episode(policy)


def check_each_role_missing(policy) -> None:
    for role in Role:
        cams = {c.name for c in policy.spec.cameras if c.role is role}
        if cams:
            _episode(policy, missing=cams)


def check_all_vision_missing(policy) -> None:
    _episode(policy, missing={c.name for c in policy.spec.cameras})


def check_seed_determinism(policy) -> None:
    a, b = _episode(policy, seed=7), _episode(policy, seed=7)
    if not np.array_equal(a.actions, b.actions):
        d = float(np.max(np.abs(a.actions - b.actions)))
        raise CheckFailed(f"reset(seed=7) twice gave different chunks (max |Δ| = {d:.3g}); "
                          "seed the policy's sampling from reset(seed): the benchmark is paired")


def check_mask_invariance(policy) -> None:
    """A masked camera contributes nothing (eq. 11): what it showed cannot change the chunk."""
    if not policy.spec.supports_masks:
        return
    for c in policy.spec.cameras:
        a = _episode(policy, missing={c.name}, warmup={c.name: np.zeros(c.shape, np.uint8)})
        b = _episode(policy, missing={c.name}, warmup={c.name: np.full(c.shape, 255, np.uint8)})
        if not np.array_equal(a.actions, b.actions):
            raise CheckFailed(
                f"spec.supports_masks is True but camera {c.name!r} still matters while missing "
                f"(max |Δ| = {float(np.max(np.abs(a.actions - b.actions))):.3g}): exclude its "
                "visual tokens through the attention mask, or declare supports_masks=False")


def check_policy_fork(policy) -> None:
    """A Forkable policy restores exactly: a fault rollout forked from its healthy rollout's
    state answers as a replay from step 0 would (mail_sdk.bench.forks)."""
    if not isinstance(policy, Forkable):
        return
    s = policy.spec
    obs = [make_observation(s.cameras, s.proprio_dim or 9, seed=i, query=i) for i in range(3)]
    policy.reset(7, INSTRUCTION)
    _act(policy, obs[0], "query 0")
    blob = policy.snapshot()
    a = [_act(policy, o, f"query {o.query}").actions for o in obs[1:]]
    _episode(policy, seed=8)  # somewhere else, then back
    policy.reset(7, INSTRUCTION)
    policy.restore(blob)
    b = [_act(policy, o, f"query {o.query} after restore").actions for o in obs[1:]]
    if not all(np.array_equal(x, y) for x, y in zip(a, b)):
        raise CheckFailed("reset(seed=7), restore(snapshot()) and the same observations gave "
                          "other chunks: the snapshot misses part of the policy's state (its "
                          "RNG, its history), so a forked fault rollout would differ from a "
                          "replay; save all of it, or do not declare snapshot/restore")


POLICY_CHECKS: list[Callable] = [
    check_policy_spec, check_healthy, check_each_role_missing, check_all_vision_missing,
    check_seed_determinism, check_mask_invariance, check_policy_fork,
]


# -- predictor and gate checks ---------------------------------------------------------------

CHECK_ENV = EnvSpec(
    cameras=(CameraSpec(name="wrist", role=Role.WRIST, height=64, width=64),
             CameraSpec(name="left", role=Role.THIRD_PERSON, height=64, width=64),
             CameraSpec(name="right", role=Role.THIRD_PERSON, height=64, width=64)),
    action_dim=7, proprio_dim=9,
    proprio_layout={"eef_pos": (0, 3), "eef_quat": (3, 7), "gripper": (7, 9)},
)


def check_predictor_contract(predictor) -> None:
    if not isinstance(predictor, Predictor):
        raise CheckFailed(f"{type(predictor).__name__} is not a Predictor: needs start() and "
                          "predict()")
    for role in Role:
        lost = CHECK_ENV.cameras_of(role)
        names = {c.name for c in lost}
        history = [make_observation(CHECK_ENV.cameras, 9, seed=s, query=s) for s in range(3)]
        try:
            predictor.start(lost, history, CHECK_ENV)
            pred = predictor.predict(make_observation(CHECK_ENV.cameras, 9, missing=names,
                                                      query=3), np.zeros((8, 7)))
        except Exception as e:  # noqa: BLE001
            raise CheckFailed(f"predicting lost {role.value} cameras raised "
                              f"{type(e).__name__}: {e}") from e
        if not isinstance(pred, Prediction):
            raise CheckFailed(f"predict() returned {type(pred).__name__}, not Prediction")
        if set(pred.frames) != names:
            raise CheckFailed(f"predict() for lost {sorted(names)} returned frames for "
                              f"{sorted(pred.frames)}")
        for c in lost:
            try:
                c.check_pixels(np.asarray(pred.frames[c.name]), "prediction")
            except ValueError as e:
                raise CheckFailed(str(e)) from e
        bad = {k: v for k, v in pred.diagnostics.items() if not np.isfinite(v)}
        if bad:
            raise CheckFailed(f"diagnostics must be finite numbers, got {bad}")


def check_gate_contract(gate) -> None:
    if not isinstance(gate, Gate):
        raise CheckFailed(f"{type(gate).__name__} is not a Gate: needs check()")
    for role in Role:
        v = gate.check({}, role=role, steps_since_onset=0, generations=0)
        if not isinstance(v, Verdict):
            raise CheckFailed(f"check() returned {type(v).__name__}, not Verdict")


# -- env and suite checks --------------------------------------------------------------------

@dataclass
class EnvUnderTest:
    """An env with the scene it is checked on (and the task that scene belongs to)."""

    env: object
    scene: Scene
    task: TaskSpec | None = None


def check_suite_contract(suite) -> None:
    if not isinstance(suite, Suite):
        raise CheckFailed(f"{type(suite).__name__} is not a Suite: it lacks "
                          f"{', '.join(m for m in members(Suite) if not hasattr(suite, m))}")
    if not suite.tasks or not all(isinstance(t, TaskSpec) for t in suite.tasks):
        raise CheckFailed("suite.tasks must be a non-empty tuple of TaskSpec")
    for t in suite.tasks:
        scenes = suite.scenes(t.name)
        if not scenes or not all(isinstance(sc, Scene) for sc in scenes):
            raise CheckFailed(f"suite.scenes({t.name!r}) must be a non-empty list of Scene")
        wrong = [sc.key for sc in scenes if sc.suite != suite.name or sc.task != t.name]
        if wrong:
            raise CheckFailed(f"suite.scenes({t.name!r}) returned scenes of another suite or "
                              f"task: {wrong[:3]}")


def check_env_spec(t: EnvUnderTest) -> None:
    env = t.env
    if not isinstance(env, Env):
        raise CheckFailed(f"{type(env).__name__} is not an Env: it lacks "
                          f"{', '.join(m for m in members(Env) if not hasattr(env, m))}")
    spec = env.spec
    if not isinstance(spec, EnvSpec):
        raise CheckFailed(f"env.spec must be an EnvSpec, got {type(spec).__name__}")
    names = [c.name for c in spec.cameras]
    if len(set(names)) != len(names):
        raise CheckFailed(f"env.spec.cameras names a camera twice: {names}")
    for key, (a, b) in spec.proprio_layout.items():
        if not 0 <= a < b <= spec.proprio_dim:
            raise CheckFailed(f"env.spec.proprio_layout[{key!r}] = [{a}, {b}) is outside the "
                              f"{spec.proprio_dim}-D proprio")
    if t.task is not None and t.task.cameras:
        want = [(c.name, c.role, c.shape) for c in t.task.cameras]
        have = [(c.name, c.role, c.shape) for c in spec.cameras]
        if want != have:
            raise CheckFailed(f"task {t.task.name!r} declares cameras {want} but its env has "
                              f"{have}")


def _reset(t: EnvUnderTest) -> None:
    try:
        t.env.reset(t.scene)
    except Exception as e:  # noqa: BLE001
        raise CheckFailed(f"reset({t.scene.key}) raised {type(e).__name__}: {e}") from e


def _proprio(env, when: str) -> np.ndarray:
    p = np.asarray(env.proprio())
    if p.shape != (env.spec.proprio_dim,) or not np.all(np.isfinite(p)):
        raise CheckFailed(f"proprio() {when} must be {env.spec.proprio_dim} finite numbers, got "
                          f"shape {p.shape}")
    for part, width in env.spec.proprio_parts.items():
        if not isinstance(env, NamedProprio):
            raise CheckFailed("env.spec.proprio_parts offers parts but the env has no "
                              "proprio_of(parts) (NamedProprio)")
        try:
            v = np.asarray(env.proprio_of([part]))
        except Exception as e:  # noqa: BLE001
            raise CheckFailed(f"proprio_of([{part!r}]) {when} raised {type(e).__name__}: "
                              f"{e}") from e
        if v.shape != (width,) or not np.all(np.isfinite(v)):
            raise CheckFailed(f"proprio_of([{part!r}]) {when} must be {width} finite numbers "
                              f"(env.spec.proprio_parts), got shape {v.shape}")
        if part in env.spec.proprio_layout and not np.array_equal(
                v, p[slice(*env.spec.proprio_layout[part])]):
            raise CheckFailed(f"proprio_of([{part!r}]) {when} differs from proprio()'s "
                              f"proprio_layout slice {env.spec.proprio_layout[part]}")
    return p


def check_env_reset(t: EnvUnderTest) -> None:
    _reset(t)
    _proprio(t.env, "after reset")
    if not isinstance(t.env.success(), (bool, np.bool_)):
        raise CheckFailed("success() must return a bool")
    if not isinstance(t.env.state_digest(), str):
        raise CheckFailed("state_digest() must return a str")


def check_env_render(t: EnvUnderTest) -> None:
    _reset(t)
    env = t.env
    if env.render([]):
        raise CheckFailed("render([]) returned images: an env renders only the cameras asked for")
    for cams in [[c] for c in env.spec.cameras] + [list(env.spec.cameras)]:
        names = [c.name for c in cams]
        imgs = env.render(names)
        if set(imgs) != set(names):
            raise CheckFailed(f"render({names}) returned {sorted(imgs)}: exactly the cameras "
                              "asked for, no more (an interrupted camera is never rendered)")
        for c in cams:
            try:
                c.check_pixels(np.asarray(imgs[c.name]), "env.render")
            except ValueError as e:
                raise CheckFailed(str(e)) from e


def _run(t: EnvUnderTest, n: int) -> str:
    for _ in range(n):
        t.env.step(np.zeros(t.env.spec.action_dim))
    _proprio(t.env, "after a step")
    return t.env.state_digest()


def check_env_determinism(t: EnvUnderTest) -> None:
    """Same scene + same actions ⇒ same state: the benchmark is paired (§3.2)."""
    _reset(t)
    start, a = t.env.state_digest(), _run(t, 5)
    _reset(t)
    if t.env.state_digest() != start:
        raise CheckFailed(f"two resets to {t.scene.key} gave different states: every rollout "
                          "must start from the frozen scene's exact state")
    if _run(t, 5) != a:
        raise CheckFailed("the same 5 actions from the same scene gave different states")


def check_env_fork(t: EnvUnderTest) -> None:
    """A Forkable env restores exactly: a fork continues as the original did."""
    if not isinstance(t.env, Forkable):
        return
    _reset(t)
    _run(t, 2)
    blob = t.env.snapshot()
    a = _run(t, 3)
    t.env.restore(blob)
    if _run(t, 3) != a:
        raise CheckFailed("restore(snapshot()) then the same 3 actions gave another state: the "
                          "snapshot misses part of the state (controller, gripper, Python-side)")


ENV_CHECKS: list[Callable] = [check_env_spec, check_env_reset, check_env_render,
                              check_env_determinism, check_env_fork]
# A failure of these makes every later check repeat it.
_FIRST = (check_policy_spec, check_predictor_contract, check_gate_contract, check_suite_contract,
          check_env_spec)


def run_checks(obj, checks: list[Callable]) -> list[CheckResult]:
    """Run ``checks`` in order; a check that raises anything is a FAIL naming the exception."""
    results = []
    for check in checks:
        try:
            check(obj)
            results.append(CheckResult(check.__name__, True))
        except CheckFailed as e:
            results.append(CheckResult(check.__name__, False, str(e)))
        except Exception as e:  # noqa: BLE001 — a plugin that raises is a finding, not a crash
            results.append(CheckResult(check.__name__, False,
                                       f"raised {type(e).__name__}: {e}"))
        if not results[-1].ok and check in _FIRST:
            break
    return results


def check_policy(policy) -> list[CheckResult]:
    return run_checks(policy, POLICY_CHECKS)


# -- policy against a suite ------------------------------------------------------------------

def check_task(policy, env, task: str, scene=None,
               cameras: Mapping[str, str] | None = None) -> None:
    """The policy's cameras (names, roles, sizes), action and proprio dimensions against one
    task's env; with ``scene``, one real observation rendered from it and one ``act()``.

    Args:
        cameras: the arm's camera mapping for this task (policy name → env camera).
    """
    from .bench.cameras import CameraMapError, camera_view
    from .bench.engine import EngineError, _policy_cameras, _policy_proprio

    try:
        env = camera_view(env, cameras, task)
        cams = _policy_cameras(tuple(policy.spec.cameras), env.spec)
    except (EngineError, CameraMapError) as e:
        raise CheckFailed(str(e)) from None
    s, e = policy.spec, env.spec
    if s.action_dim != e.action_dim:
        raise CheckFailed(f"policy action_dim {s.action_dim} ≠ env action_dim {e.action_dim}")
    try:
        read_parts = _policy_proprio(s, env)
    except EngineError as err:
        raise CheckFailed(str(err)) from None
    if read_parts is None and s.proprio_dim is not None and s.proprio_dim != e.proprio_dim:
        raise CheckFailed(f"policy proprio_dim {s.proprio_dim} ≠ env proprio_dim "
                          f"{e.proprio_dim} (layout: {e.proprio_layout}); a policy can name "
                          f"the parts it reads (PolicySpec.proprio_parts) from those the env "
                          f"offers: {sorted(e.proprio_parts) or 'none'}")
    if scene is None:
        return
    env.reset(scene)
    proprio = np.asarray(env.proprio())
    if proprio.shape != (e.proprio_dim,):
        raise CheckFailed(f"env proprio has shape {proprio.shape}, its spec says "
                          f"({e.proprio_dim},)")
    if read_parts is not None:
        try:
            proprio = read_parts()
        except EngineError as err:
            raise CheckFailed(str(err)) from None
    pixels = env.render([c.name for c in cams])
    frames = {}
    for c in cams:
        try:
            c.check_pixels(np.asarray(pixels[c.name]), f"render of {c.name!r}")
        except ValueError as err:
            raise CheckFailed(str(err)) from None
        frames[c.name] = Frame(camera=c.name, pixels=pixels[c.name],
                               provenance=Provenance.CAMERA, step=0)
    try:
        policy.reset(0, INSTRUCTION)
    except Exception as err:  # noqa: BLE001
        raise CheckFailed(f"reset(seed=0) raised: {type(err).__name__}: {err}") from err
    _act(policy, Observation(frames=frames, proprio=proprio, instruction=INSTRUCTION, step=0,
                             query=0), f"a real observation of {task!r} scene {scene.index}")


def check_suite(policy, suite, *, tasks: Iterable[str] | None = None, render: bool = True,
                cameras: Mapping[str, Mapping[str, str]] | None = None) -> list[CheckResult]:
    """``check_task`` on every task of ``suite`` (one env at a time), one result per task.

    Args:
        tasks: a subset of the suite's tasks (default: all).
        render: also render the first bench scene and act on it (slower, and real).
        cameras: the arm's per-task camera mapping (``Arm.cameras``).
    """
    known = [t.name for t in suite.tasks]
    results = [CheckResult(f"check_task[{n}]", False, f"suite {suite.name!r} has no task "
                                                     f"{n!r}; tasks: {', '.join(known)}")
               for n in (tasks or ()) if n not in known]
    for t in suite.tasks:
        if tasks is not None and t.name not in tasks:
            continue
        name = f"check_task[{t.name}]"
        try:
            env = suite.make_env(t.name)
        except Exception as e:  # noqa: BLE001
            results.append(CheckResult(name, False, f"making the env raised "
                                                    f"{type(e).__name__}: {e}"))
            continue
        try:
            scene = suite.scenes(t.name, "bench")[0] if render else None
            check_task(policy, env, t.name, scene, (cameras or {}).get(t.name))
            results.append(CheckResult(name, True))
        except CheckFailed as e:
            results.append(CheckResult(name, False, str(e)))
        finally:
            env.close()
    return results
