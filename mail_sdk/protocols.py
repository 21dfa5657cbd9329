"""The behaviour contracts of the SDK (DESIGN.md "Protocols"): Policy, Predictor, Gate, Env, Suite.

Capabilities are declared as data (``PolicySpec``, ``EnvSpec``) so a harness can validate a
plugin before running it. Every protocol is ``runtime_checkable``.
"""

from __future__ import annotations

from typing import Literal, Mapping, Protocol, Sequence, runtime_checkable

import numpy as np
from pydantic import Field

from .types import ActionChunk, CameraSpec, FrozenModel, Observation, Role

__all__ = [
    "PolicySpec", "EnvSpec", "TaskSpec", "Scene", "Prediction", "Verdict",
    "Policy", "Predictor", "Gate", "Env", "Suite",
    "Forkable", "Instructed", "NamedProprio", "Privileged", "Batched", "Closeable",
    "SceneStored", "members",
]


class PolicySpec(FrozenModel):
    """What a policy declares about itself."""

    cameras: tuple[CameraSpec, ...]
    action_dim: int = Field(gt=0)
    horizon: int = Field(gt=0, description="action horizon h of a chunk")
    proprio_dim: int | None = None
    proprio_parts: tuple[str, ...] | None = Field(
        None, description="named proprio parts the policy reads, in this order (e.g. "
        "('joint_pos', 'gripper_qpos')), assembled by the engine from what the env offers "
        "(EnvSpec.proprio_parts); None: the env's default proprio vector"
    )
    supports_masks: bool = Field(
        False, description="missing cameras are masked out (eq. 11): their pixels cannot matter"
    )
    weights: str | None = Field(
        None, description="identity of the weights behind the policy (e.g. a checkpoint digest); "
        "a results store refuses to mix one arm's rollouts from different weights"
    )


class EnvSpec(FrozenModel):
    """What an environment provides: cameras with roles, action and proprio layout."""

    cameras: tuple[CameraSpec, ...]
    action_dim: int = Field(gt=0)
    proprio_dim: int = Field(gt=0)
    proprio_layout: dict[str, tuple[int, int]] = Field(
        default_factory=dict,
        description="named [start, stop) slices of proprio, e.g. eef_pos, eef_quat, base_pos, base_yaw",
    )
    proprio_parts: dict[str, int] = Field(
        default_factory=dict,
        description="named parts the env assembles on request (NamedProprio) with their "
        "widths: its layout's slices and extras such as joint_pos; the default proprio "
        "vector stays as proprio_layout says",
    )
    control_hz: float = 20.0

    def cameras_of(self, role: Role) -> tuple[CameraSpec, ...]:
        return tuple(c for c in self.cameras if c.role is role)


class TaskSpec(FrozenModel):
    """One task of a suite: horizon T_max in control steps, category, instruction, cameras."""

    name: str
    horizon: int = Field(gt=1)
    category: str
    instruction: str
    cameras: tuple[CameraSpec, ...] = Field(
        (), description="the task's cameras with their roles, in input order, as its env's "
        "spec will declare them (empty: known only once an env is made)")


class Scene(FrozenModel):
    """A frozen scene's identity. Its settled state lives in the suite's scene store."""

    suite: str
    task: str
    index: int = Field(ge=0)
    split: Literal["bench", "train"] = "bench"
    seed: int

    @property
    def key(self) -> str:
        return f"{self.task}/{self.split}/{self.index:04d}"


class Prediction(FrozenModel):
    """Candidate frames for the lost cameras and the route's diagnostics z_{q,k} (eq. 8)."""

    frames: dict[str, np.ndarray]
    diagnostics: dict[str, float] = Field(default_factory=dict)
    generations: int = Field(0, ge=0, description="generated blocks so far (world-model routes)")


class Verdict(FrozenModel):
    """A gate's ρ_q (the product of its checks, §4.3) and the checks that failed, by name."""

    accept: bool
    failed: tuple[str, ...] = ()


@runtime_checkable
class Policy(Protocol):
    """A VLA policy: queried every few control steps, returns a chunk of h actions (eq. 3)."""

    spec: PolicySpec

    def reset(self, seed: int, instruction: str) -> None:
        """Start an episode. Sampling must be a function of ``seed``: the benchmark is paired."""

    def act(self, observation: Observation) -> ActionChunk:
        """Return an ActionChunk of shape (spec.horizon, spec.action_dim)."""


@runtime_checkable
class Predictor(Protocol):
    """Proposes frames for lost cameras from what the runtime really has — never sim state."""

    def start(
        self, lost: Sequence[CameraSpec], history: Sequence[Observation], env: EnvSpec
    ) -> None:
        """Called at q_f with the observations of queries < q_f (real frames only)."""

    def predict(self, observation: Observation, executed: np.ndarray) -> Prediction:
        """At each query ≥ q_f: ``observation`` has the lost cameras missing; ``executed`` are
        the actions run since the previous query, shape (k, action_dim)."""


@runtime_checkable
class Gate(Protocol):
    """Turns a route's diagnostics into ρ_q; route-specific rules (tenancy, caps) live here."""

    def check(
        self,
        diagnostics: Mapping[str, float],
        *,
        role: Role,
        steps_since_onset: int,
        generations: int,
    ) -> Verdict:
        """Return ρ_q, the product of the route's checks (§4.3).

        The core keeps c_q = c_{q-1} ∧ ρ_q (eq. 9)."""


@runtime_checkable
class Env(Protocol):
    """A simulator (or robot) that starts from a frozen scene and renders only what is asked."""

    spec: EnvSpec

    def reset(self, scene: Scene) -> None:
        """Load the scene's settled state, byte-identical for every rollout of every arm."""

    def step(self, action: np.ndarray) -> None: ...

    def proprio(self) -> np.ndarray: ...

    def render(self, cameras: Sequence[str]) -> dict[str, np.ndarray]:
        """Render only ``cameras`` (upright uint8 H×W×3); an interrupted camera is never asked."""

    def success(self) -> bool: ...

    def state_digest(self) -> str:
        """A short hash of the simulator state, compared by the pre-onset audit."""

    def close(self) -> None: ...


# -- optional behaviour, declared (the engine tests isinstance, never probes attributes) -------

@runtime_checkable
class Forkable(Protocol):
    """An env or a policy whose complete state can be saved and restored exactly, so a rollout
    forks: a fault rollout starts from its healthy rollout's state at T_f instead of replaying
    the prefix (``mail_sdk.bench.forks``). Both must declare it, or fault rollouts replay."""

    def snapshot(self) -> bytes:
        """Complete state. An env: simulator integration state and controller/gripper state.
        A policy (after ``reset``, between queries): its RNG and whatever history it keeps."""

    def restore(self, snapshot: bytes) -> None:
        """Set the state ``snapshot`` holds (an env: of the same task; a policy: after
        ``reset`` with the same seed and instruction)."""


@runtime_checkable
class Instructed(Protocol):
    """An env whose scene carries its own instruction (e.g. a RoboCasa kitchen's wording);
    the policy gets it instead of the task's."""

    def instruction(self) -> str: ...


@runtime_checkable
class NamedProprio(Protocol):
    """An env that assembles proprioception from named parts (``EnvSpec.proprio_parts``) for a
    policy that names the parts it reads (``PolicySpec.proprio_parts``), e.g. joint positions
    that its default vector lacks."""

    def proprio_of(self, parts: Sequence[str]) -> np.ndarray:
        """The named parts, concatenated in the order given."""


@runtime_checkable
class Privileged(Protocol):
    """A policy that reads simulator state (a scripted expert): bound to the env before each
    reset; its rollouts are flagged and it is never a benchmark arm."""

    def bind(self, env: Env) -> None: ...


@runtime_checkable
class Batched(Protocol):
    """A policy that answers the queries of several rollouts in one call (one forward pass of
    a batch: what fills a GPU), e.g. for a server with many clients.

    Called on any one instance with ``(instance, observation)`` pairs: each ``instance`` is
    the policy object of one rollout (same class and ``PolicySpec``, hence the same weights,
    as the one called), reset for that rollout and carrying its own episode state (seed,
    RNG, history, instruction). Result ``i`` must equal ``instance_i.act(observation_i)`` bit
    for bit and leave ``instance_i`` in the state that call would, whatever else is in the
    batch: batching never changes a paired rollout.
    """

    def act_batch(self, queries: Sequence[tuple[Policy, Observation]]) -> list[ActionChunk]: ...


@runtime_checkable
class Closeable(Protocol):
    """A plugin holding resources (a connection, a GPU model): closed when its worker is done."""

    def close(self) -> None: ...


@runtime_checkable
class SceneStored(Protocol):
    """A suite whose frozen scenes live in a content-addressed store: a harness whose suite runs
    in another environment compares the digests of both sides before any rollout."""

    def scene_digest(self) -> str:
        """A hash of the scene store's manifest ("" while no scenes are built)."""


def members(protocol: type) -> tuple[str, ...]:
    """The attributes and methods a protocol requires, in declaration order."""
    own = [n for n in vars(protocol) if not n.startswith("_")]
    return tuple(dict.fromkeys([*getattr(protocol, "__annotations__", {}), *own]))


@runtime_checkable
class Suite(Protocol):
    """A fixed list of tasks with their frozen scenes."""

    name: str
    tasks: tuple[TaskSpec, ...]

    def scenes(self, task: str, split: Literal["bench", "train"] = "bench") -> list[Scene]: ...

    def make_env(self, task: str) -> Env: ...
