"""The suites as data (tasks, horizons, categories, cameras, placements) and the Suite objects.

Each suite is one YAML file in its plugin's ``data/`` folder: nothing about a task lives in code.
``EmbeddedSuite`` (robosuite's own tasks, CPU, no downloads, the default) and the suites of
other robosuite-based plugins (``mail-robocasa``) are :class:`DataSuite` s satisfying
``mail_sdk.protocols.Suite``; their scenes come from the frozen-scene store (``scenes.py``).
"""

from __future__ import annotations

import difflib
import hashlib
import json
from functools import cached_property
from importlib import resources
from pathlib import Path
from typing import Any, Literal

import yaml
from pydantic import Field, ValidationError, model_validator

from mail_sdk.errors import MailError
from mail_sdk.plugins import validation_summary
from mail_sdk.protocols import Scene, TaskSpec
from mail_sdk.types import CameraSpec, FrozenModel, Role

__all__ = [
    "PlacementRange", "PrivilegedItem", "TaskData", "SuiteData", "load_suite_data",
    "read_suite_file",
    "suite_names", "scene_seed", "DataSuite", "EmbeddedSuite", "EmbeddedLongSuite",
    "UnknownNameError",
    "unknown_name",
]

Split = Literal["bench", "train"]
SPLITS: tuple[str, ...] = ("bench", "train")


class UnknownNameError(MailError, LookupError):
    """An unknown suite / task / camera / split; the message lists the valid names."""


def unknown_name(kind: str, name: str, known: list[str] | tuple[str, ...], where: str = "") -> str:
    """The one message for an unknown name: did-you-mean plus the valid names."""
    close = difflib.get_close_matches(name, list(known), n=1)
    hint = f" Did you mean {close[0]!r}?" if close else ""
    at = f" in {where}" if where else ""
    return f"unknown {kind} {name!r}{at}.{hint} Valid {kind}s: {', '.join(known)}"


class PlacementRange(FrozenModel):
    """Overrides of one robosuite placement sampler (relative to its reference position).

    ``None`` keeps robosuite's value; ``rotation="any"`` is a uniform yaw in [0, 2π).
    """

    x_range: tuple[float, float] | None = None
    y_range: tuple[float, float] | None = None
    rotation: tuple[float, float] | float | Literal["any"] | None = None


class PrivilegedItem(FrozenModel):
    """One piece of simulator ground truth the scripted experts may read.

    Exactly one of ``body`` (pose), ``site`` (position) or ``joint`` (qpos, anchor, axis).
    ``placed`` names the body the placement sampler moves, when it is not the item itself
    (e.g. a door's handle site moves with ``Door_main``); the blind expert maps the item
    through the rigid transform that takes that body to the centre of its placement range.
    """

    body: str | None = None
    site: str | None = None
    joint: str | None = None
    placed: str | None = None

    @model_validator(mode="after")
    def _one_kind(self) -> "PrivilegedItem":
        given = [k for k in ("body", "site", "joint") if getattr(self, k) is not None]
        if len(given) != 1:
            raise ValueError(f"give exactly one of body / site / joint, got {given or 'none'}")
        return self

    @property
    def kind(self) -> str:
        return "body" if self.body else "site" if self.site else "joint"

    @property
    def element(self) -> str:
        return self.body or self.site or self.joint  # type: ignore[return-value]


class TaskData(FrozenModel):
    """One task of a suite, as written in its YAML file."""

    name: str
    env: str = Field(description="the simulator's environment class, e.g. robosuite 'Lift'")
    horizon: int = Field(gt=1, description="T_max in control steps")
    category: str
    instruction: str
    cameras: dict[str, Role] = Field(description="camera name → visual role, in input order "
                                     "(default: the suite's cameras)")
    kwargs: dict[str, Any] = Field(default_factory=dict, description="extra env constructor "
                                   "arguments")
    placement: dict[str, PlacementRange] = Field(default_factory=dict,
                                                 description="sampler name → range overrides")
    privileged: dict[str, PrivilegedItem] = Field(default_factory=dict)
    expert: str | None = Field(None, description="scripted expert of mail_robosuite.experts")

    @model_validator(mode="after")
    def _cameras(self) -> "TaskData":
        roles = set(self.cameras.values())
        if Role.WRIST not in roles or Role.THIRD_PERSON not in roles:
            raise ValueError(f"task {self.name!r}: cameras must include a wrist and a "
                             f"third-person camera, got {dict(self.cameras)}")
        return self

    def spec(self, image_size: int) -> TaskSpec:
        cams = tuple(CameraSpec(name=n, role=r, height=image_size, width=image_size)
                     for n, r in self.cameras.items())
        return TaskSpec(name=self.name, horizon=self.horizon, category=self.category,
                        instruction=self.instruction, cameras=cams)


class SuiteData(FrozenModel):
    """A suite as data: the task list plus how its frozen scenes are made."""

    name: str
    backend: Literal["robosuite", "robocasa"]
    description: str = ""
    robot: str
    control_hz: float = Field(20.0, gt=0)
    image_size: int = Field(128, gt=0)
    n_bench: int = Field(gt=0, description="benchmark scenes per task")
    n_train: int = Field(ge=0, description="training scenes per task (disjoint seeds)")
    settle_steps: int = Field(10, ge=0, description="hold actions before the state is frozen")
    hold_action: tuple[float, ...] | None = Field(
        None, description="the settling action (default: zero deltas, gripper open = −1)")
    construction_seed: int = 0
    shipped: bool = Field(False, description="frozen scenes ship inside the package")
    per_scene_model: bool = Field(False, description="each scene has its own model (RoboCasa "
                                  "kitchens): reset loads the scene's XML when it differs")
    requires: dict[str, str] = Field(default_factory=dict,
                                     description="pinned versions checked at start")
    env_kwargs: dict[str, Any] = Field(default_factory=dict,
                                       description="constructor arguments of every task")
    categories: tuple[str, ...] = ()
    cameras: dict[str, Role] | None = Field(None, description="cameras of every task that "
                                            "declares none")
    tasks: tuple[TaskData, ...]

    @model_validator(mode="before")
    @classmethod
    def _default_cameras(cls, raw: Any) -> Any:
        if isinstance(raw, dict) and raw.get("cameras") and isinstance(raw.get("tasks"), list):
            raw = dict(raw)
            raw["tasks"] = [t if not isinstance(t, dict) or "cameras" in t else
                            {**t, "cameras": raw["cameras"]} for t in raw["tasks"]]
        return raw

    @model_validator(mode="after")
    def _check(self) -> "SuiteData":
        names = [t.name for t in self.tasks]
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            raise ValueError(f"suite {self.name!r}: duplicate task names {dup}")
        if self.categories:
            bad = sorted({t.category for t in self.tasks} - set(self.categories))
            if bad:
                raise ValueError(f"suite {self.name!r}: categories {bad} are not declared in "
                                 f"categories {list(self.categories)}")
        return self

    @property
    def task_names(self) -> tuple[str, ...]:
        return tuple(t.name for t in self.tasks)

    def task(self, name: str) -> TaskData:
        """The task called ``name``; an unknown name lists the valid ones."""
        for t in self.tasks:
            if t.name == name:
                return t
        raise UnknownNameError(unknown_name("task", name, self.task_names,
                                            f"suite {self.name!r}"))

    def n_scenes(self, split: str) -> int:
        if split not in SPLITS:
            raise UnknownNameError(unknown_name("split", split, SPLITS))
        return self.n_bench if split == "bench" else self.n_train

    def sha256(self) -> str:
        """Hash of everything that shapes a frozen scene (a change needs a rebuild); horizons,
        categories, cameras, instructions and expert data do not, and are left out."""
        shaping = self.model_dump(mode="json", include={
            "name", "backend", "robot", "control_hz", "n_bench", "n_train", "settle_steps",
            "hold_action", "construction_seed", "per_scene_model", "requires", "env_kwargs"})
        shaping["tasks"] = [t.model_dump(mode="json", include={"name", "env", "kwargs",
                                                               "placement"})
                            for t in self.tasks]
        blob = json.dumps(shaping, sort_keys=True).encode()
        return hashlib.sha256(blob).hexdigest()


def suite_names() -> tuple[str, ...]:
    """Names of the installed suites defined by a YAML file (a :class:`DataSuite`)."""
    from mail_sdk.plugins import get_manager

    return tuple(sorted(n for n, e in get_manager().registry("suites").items()
                        if _data_suite_class(e) is not None))


def _data_suite_class(entry) -> "type[DataSuite] | None":
    try:
        cls = entry.resolve()
    except Exception:  # noqa: BLE001 — a broken plugin is reported by `mail plugins`
        return None
    return cls if isinstance(cls, type) and issubclass(cls, DataSuite) else None


def read_suite_file(path) -> SuiteData:
    """Read and validate one suite YAML file (any path)."""
    raw = yaml.safe_load(Path(path).read_text() if not hasattr(path, "read_text")
                         else path.read_text())
    try:
        return SuiteData.model_validate(raw)
    except ValidationError as e:
        raise ValueError(f"suite data {path}: {validation_summary(e)}") from None


def load_suite_data(name: str) -> SuiteData:
    """The data of the installed suite ``name`` (a registered :class:`DataSuite`).

    Raises:
        UnknownNameError: unknown suite, or one not defined by a suite file (the message lists
            the valid names).
        PluginError: the suite's plugin cannot be imported (naming plugin and cause).
        ValueError: the file does not validate (the message names the file and the field).
    """
    from mail_sdk.plugins import get_manager

    entries = get_manager().registry("suites")
    if name not in entries:
        raise UnknownNameError(unknown_name("suite", name, suite_names()))
    cls = entries[name].resolve()  # a broken plugin says so, rather than "unknown suite"
    if not (isinstance(cls, type) and issubclass(cls, DataSuite)):
        raise UnknownNameError(f"suite {name!r} is not defined by a suite file (a DataSuite); "
                               f"those are: {', '.join(suite_names())}")
    return cls.read_data()


def scene_seed(suite: str, task: str, split: str, index: int) -> int:
    """The per-scene placement seed: a hash of the scene's identity, so splits never share one."""
    digest = hashlib.sha256(f"{suite}/{task}/{split}/{index}".encode()).digest()
    return int.from_bytes(digest[:4], "little")


class DataSuite:
    """A Suite over one YAML file and its frozen-scene store (robosuite-based backends).

    Subclasses set ``DATA_FILE`` (the suite's YAML, e.g. ``resources.files(pkg) / "data" /
    "x.yaml"``) and implement :meth:`env_class` and :meth:`freezer`.
    """

    DATA_FILE: Any = None

    class Config(FrozenModel):
        scenes_dir: str | None = Field(None, description="frozen-scene store (default: shipped "
                                       "with the package, else $MAIL_SCENES_DIR or ~/.cache)")
        fast_render: bool = Field(True, description="image-sized buffer, no MSAA/shadows/"
                                  "reflections")
        image_size: int | None = Field(None, gt=0, description="camera side; default: the suite's")

    def __init__(self, config: "DataSuite.Config | None" = None, **kwargs: Any):
        self.config = config or self.Config(**kwargs)
        self.data = self.read_data()
        self.name = self.data.name
        size = self.config.image_size or self.data.image_size
        self.tasks: tuple[TaskSpec, ...] = tuple(t.spec(size) for t in self.data.tasks)

    @classmethod
    def read_data(cls) -> SuiteData:
        return read_suite_file(cls.DATA_FILE)

    @cached_property
    def store(self):
        from .scenes import SceneStore

        return SceneStore.open(self.data, self.config.scenes_dir)

    def task(self, name: str) -> TaskData:
        return self.data.task(name)

    def scenes(self, task: str, split: Split = "bench") -> list[Scene]:
        """The task's frozen scenes of ``split`` (identities; states live in the store)."""
        self.data.task(task)
        n = self.data.n_scenes(split)
        return [Scene(suite=self.name, task=task, index=i, split=split,
                      seed=scene_seed(self.name, task, split, i)) for i in range(n)]

    def scene_digest(self) -> str:
        """SHA-256 of the scene store's manifest, which holds every file's hash ("" while no
        scenes are built): a suite served from another environment must report the same."""
        from .scenes import MANIFEST

        path = self.store.root / MANIFEST
        return hashlib.sha256(path.read_bytes()).hexdigest() if path.is_file() else ""

    def suite_info(self) -> dict[str, dict]:
        """task → {n_scenes, category, horizon}, the shape the results store records."""
        return {t.name: {"n_scenes": self.data.n_bench, "category": t.category,
                         "horizon": t.horizon} for t in self.data.tasks}

    def env_class(self) -> type:
        """The Env class of this suite's backend (imports the simulator)."""
        raise NotImplementedError

    def freezer(self):
        """What ``mail scenes build`` uses to freeze this suite's scenes."""
        raise NotImplementedError

    def make_env(self, task: str):
        """A fresh env for ``task`` (one per process: see DESIGN.md "Scale")."""
        self.data.task(task)
        cls = self.env_class()
        cfg = cls.Config(suite=self.name, task=task, fast_render=self.config.fast_render,
                         image_size=self.config.image_size, scenes_dir=self.config.scenes_dir)
        return cls(cfg, suite_data=self.data, store=self.store)


class EmbeddedSuite(DataSuite):
    """robosuite's own Panda tasks on the CPU, no downloads: the default suite."""

    DATA_FILE = resources.files("mail_robosuite") / "data" / "embedded.yaml"

    def env_class(self):
        from .robosuite_env import RobosuiteEnv

        return RobosuiteEnv

    def freezer(self):
        from .robosuite_env import Freezer

        return Freezer(self.data)


class EmbeddedLongSuite(EmbeddedSuite):
    """The embedded suite's long tasks (``data/embedded-long.yaml``): healthy completions long
    enough for the flow tenancy and the world model's generation cap to matter."""

    DATA_FILE = resources.files("mail_robosuite") / "data" / "embedded-long.yaml"
