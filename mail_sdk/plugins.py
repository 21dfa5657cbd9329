"""Plugin discovery and the registries behind ``make_policy`` & co.

Plugins are entry points of group ``mail_sdk``; first-party plugins use the same path.
Nothing is loaded at import: the first ``make_*`` or listing call loads them.

Environment:
    MAIL_PLUGINS: comma-separated allowlist of entry-point names; when set, only these load.
    MAIL_DISABLE_PLUGIN_AUTOLOAD: when "1", no entry point loads except those named in
        MAIL_PLUGINS (for reproducible runs regardless of what else is installed).
    MAIL_ENV_PYTHON: the interpreter every suite made here runs in (a child process over a
        local socket, ``mail_sdk.remote_env``), overriding the one a suite declares
        (``register(..., python=PATH)``); ``in-process`` keeps every suite in this process.
"""

from __future__ import annotations

import difflib
import importlib
import importlib.metadata as md
import os
import threading
import types
import warnings
from dataclasses import dataclass, field
from typing import Any, Callable

import pluggy
from pydantic import BaseModel, ValidationError

from . import hookspecs
from .errors import MailError

GROUP = "mail_sdk"
KINDS = ("policies", "predictors", "gates", "envs", "suites", "protocols", "commands")
SINGULAR = {"policies": "policy", "predictors": "predictor", "gates": "gate", "envs": "env",
            "suites": "suite", "protocols": "protocol", "commands": "command"}

__all__ = [
    "PluginError", "Registered", "PluginManager", "PluginSet", "get_manager", "set_manager",
    "make_policy", "make_predictor", "make_gate", "make_env", "make_suite", "shared",
    "file_key",
]


_SHARED: dict[Any, Any] = {}
_SHARED_LOCK = threading.RLock()


def shared(key: Any, load: Callable[[], Any]) -> Any:
    """``load()`` once per process for ``key``, then the same object: heavy read-only
    resources (a checkpoint's weights on a GPU) that every instance of a plugin made in this
    process shares. A Ray GPU host makes one policy or world-model instance per rollout
    worker (each with its own episode state); with this, their weights are loaded once per
    GPU. ``key`` must name the content (e.g. the file's digest), not only its path."""
    with _SHARED_LOCK:  # lockstep lanes make their instances from several threads
        if key not in _SHARED:
            _SHARED[key] = load()
        return _SHARED[key]


def file_key(path: Any, *extra: Any) -> tuple:
    """A ``shared`` key for a file's content: its resolved path and SHA-256, plus ``extra``."""
    import hashlib
    from pathlib import Path

    p = Path(path).resolve()
    return (str(p), hashlib.sha256(p.read_bytes()).hexdigest(), *extra)


class PluginError(MailError):
    """A plugin is unknown, misconfigured or broken; the message says which and how to fix it."""


@dataclass(frozen=True)
class Registered:
    """One registered factory."""

    kind: str
    name: str
    factory: Callable[..., Any] | str
    config: type[BaseModel] | None
    description: str
    plugin: str  # entry-point (or inline plugin) name that registered it
    distribution: str | None
    python: str | None = None  # suites: the interpreter of the suite's own environment

    def resolve(self) -> Callable[..., Any]:
        if not isinstance(self.factory, str):
            return self.factory
        module, _, attr = self.factory.partition(":")
        try:
            obj: Any = importlib.import_module(module)
            for part in attr.split("."):
                obj = getattr(obj, part)
        except Exception as e:  # noqa: BLE001 — report any import failure with its source
            raise PluginError(
                f"{SINGULAR[self.kind]} {self.name!r} (plugin {self.plugin!r}, "
                f"distribution {self.distribution or 'inline'}): cannot import "
                f"{self.factory!r}: {type(e).__name__}: {e}"
            ) from e
        return obj

    def config_model(self) -> type[BaseModel] | None:
        if self.config is not None:
            return self.config
        cfg = getattr(self.resolve(), "Config", None)
        return cfg if isinstance(cfg, type) and issubclass(cfg, BaseModel) else None


@dataclass
class LoadFailure:
    plugin: str
    distribution: str | None
    error: str


@dataclass(frozen=True)
class PluginSet:
    """A picklable description of a manager's plugins, so that worker processes (a local pool,
    Ray actors) rebuild exactly the plugin set the driver records for the run.

    ``inline`` holds each inline plugin as ``(name, "module:qualname", instantiate)``; one that
    cannot be imported by name elsewhere (defined inside a function, in ``__main__``) is listed
    in ``unsendable`` and refused by :meth:`manager`.
    """

    autoload: bool
    allowlist: frozenset[str] | None
    inline: tuple[tuple[str, str, bool], ...] = ()
    unsendable: tuple[str, ...] = ()

    def sendable(self) -> "PluginSet":
        """This set, if every inline plugin can be rebuilt in another process; else one error."""
        if self.unsendable:
            raise PluginError(
                f"inline plugin(s) {', '.join(map(repr, self.unsendable))} cannot be rebuilt in "
                "a worker process (defined inside a function or in __main__): define them at "
                "module level, register them through an entry point, or run in this process "
                "(--workers 0)")
        return self

    def manager(self) -> "PluginManager":
        """A fresh manager with the same plugins (in a worker process)."""
        self.sendable()
        m = PluginManager(autoload=self.autoload, allowlist=self.allowlist)
        for name, ref, instantiate in self.inline:
            module, _, attr = ref.partition(":")
            obj: Any = importlib.import_module(module)
            for part in filter(None, attr.split(".")):
                obj = getattr(obj, part)
            m.register(obj() if instantiate else obj, name=name)
        return m


@dataclass
class PluginManager:
    """Owns the pluggy manager and the registries. Make a fresh one per test."""

    autoload: bool = True
    allowlist: frozenset[str] | None = None
    pm: pluggy.PluginManager = field(init=False)
    failures: list[LoadFailure] = field(default_factory=list)
    _inline: dict[str, tuple[str, bool] | None] = field(default_factory=dict, init=False)
    _registry: dict[str, dict[str, Registered]] | None = field(default=None, init=False)
    _dists: dict[str, tuple[str, str]] = field(default_factory=dict, init=False)
    _loaded: bool = field(default=False, init=False)

    def __post_init__(self) -> None:
        self.pm = pluggy.PluginManager(GROUP)
        self.pm.add_hookspecs(hookspecs)

    @classmethod
    def from_environ(cls) -> "PluginManager":
        allow = os.environ.get("MAIL_PLUGINS")
        names = frozenset(n.strip() for n in allow.split(",") if n.strip()) if allow else None
        return cls(autoload=os.environ.get("MAIL_DISABLE_PLUGIN_AUTOLOAD", "") != "1",
                   allowlist=names)

    # -- loading -----------------------------------------------------------------------
    def register(self, plugin: object, name: str | None = None) -> None:
        """Register an inline plugin object (a module, a class, or an instance of a class
        whose constructor takes no argument, with hookimpls)."""
        name = self.pm.register(plugin, name=name)
        self._inline[name] = _reference(plugin)
        self._registry = None

    def plugin_set(self) -> PluginSet:
        """What a worker process needs to rebuild this manager's plugins."""
        return PluginSet(self.autoload, self.allowlist,
                         tuple((n, *r) for n, r in self._inline.items() if r is not None),
                         tuple(n for n, r in self._inline.items() if r is None))

    def load_entry_points(self) -> None:
        if self._loaded:
            return
        self._loaded = True
        for ep in md.entry_points(group=GROUP):
            if self.allowlist is not None and ep.name not in self.allowlist:
                continue
            if self.allowlist is None and not self.autoload:
                continue
            if self.pm.has_plugin(ep.name):
                continue
            dist = ep.dist.name if ep.dist else None
            try:
                plugin = ep.load()
                self.pm.register(plugin, name=ep.name)
            except Exception as e:  # noqa: BLE001 — one broken plugin must not break the rest
                self.failures.append(LoadFailure(ep.name, dist, f"{type(e).__name__}: {e}"))
                warnings.warn(
                    f"mail_sdk plugin {ep.name!r} (distribution {dist}) failed to load: "
                    f"{type(e).__name__}: {e}", stacklevel=2)
                continue
            if ep.dist:
                self._dists[ep.name] = (ep.dist.name, ep.dist.version)
        self._registry = None

    def _collect(self) -> dict[str, dict[str, Registered]]:
        self.load_entry_points()
        if self._registry is not None:
            return self._registry
        reg: dict[str, dict[str, Registered]] = {k: {} for k in KINDS}
        for kind in KINDS:
            # Each impl is called on its own (registration order) so names can be attributed.
            for hook_impl in getattr(self.pm.hook, f"register_{kind}").get_hookimpls():
                plugin_name = hook_impl.plugin_name
                dist = self._dists.get(plugin_name, (None, None))[0]

                def register(name, factory, *, config=None, description="", python=None,
                             _k=kind):
                    if name in reg[_k]:
                        other = reg[_k][name].plugin
                        raise PluginError(
                            f"{SINGULAR[_k]} {name!r} is registered by both plugin {other!r} "
                            f"and plugin {plugin_name!r}; uninstall one or set MAIL_PLUGINS")
                    reg[_k][name] = Registered(_k, name, factory, config, description,
                                               plugin_name, dist,
                                               None if python is None else str(python))

                try:
                    hook_impl.function(register=register)
                except PluginError:
                    raise
                except Exception as e:  # noqa: BLE001
                    self.failures.append(LoadFailure(plugin_name, dist,
                                                     f"register_{kind}: {type(e).__name__}: {e}"))
        self._registry = reg
        return reg

    # -- queries -----------------------------------------------------------------------
    def registry(self, kind: str) -> dict[str, Registered]:
        return self._collect()[kind]

    def versions(self) -> dict[str, dict[str, str | None]]:
        """Plugin name → distribution and version; recorded with every run."""
        self._collect()
        out = {}
        for name, _ in self.pm.list_name_plugin():
            dist, ver = self._dists.get(name, (None, None))
            out[name] = {"distribution": dist, "version": ver}
        return out

    def get(self, kind: str, name: str) -> Registered:
        reg = self.registry(kind)
        if name in reg:
            return reg[name]
        known = sorted(reg)
        close = difflib.get_close_matches(name, known, n=1)
        hint = f" Did you mean {close[0]!r}?" if close else ""
        broken = "".join(f"\n  (plugin {f.plugin!r} from {f.distribution} failed to load: {f.error})"
                         for f in self.failures)
        raise PluginError(f"unknown {SINGULAR[kind]} {name!r}.{hint} Known {kind}: "
                          f"{', '.join(known) or '(none)'}{self._switches()}{broken}")

    def _switches(self) -> str:
        """Why installed plugins may be missing: the environment variables that govern loading."""
        if self.allowlist is not None:
            installed = sorted({ep.name for ep in md.entry_points(group=GROUP)})
            unknown = sorted(self.allowlist - set(installed))
            allowed = ",".join(sorted(self.allowlist))
            return (f" (MAIL_PLUGINS={allowed!r} loads only the plugins it names"
                    + (f"; no installed plugin is named {', '.join(map(repr, unknown))}"
                       if unknown else "")
                    + f"; installed plugins: {', '.join(installed)})")
        if not self.autoload:
            return " (MAIL_DISABLE_PLUGIN_AUTOLOAD=1: only the core's own plugins load)"
        return ""

    def make(self, kind: str, name: str, /, **config: Any) -> Any:
        """Build ``name`` with ``config`` and check it against its protocol (Gymnasium's
        ``make`` + ``check_env``): a constructor that raises, or an object that lacks a
        member of the protocol, is one ``PluginError`` naming the plugin."""
        if kind == "suites":
            return self.make_suite(name, **config)
        return self._build(self.get(kind, name), config)

    def make_suite(self, name: str, /, python: str | None = None, **config: Any) -> Any:
        """Suite ``name``, served by a child started with ``python`` when given, else with the
        interpreter :meth:`env_python` names, else in this process."""
        entry = self.get("suites", name)
        python = self.env_python(name, python)
        if python:
            return self._remote_suite(entry, python, config)
        return self._build(entry, config)

    def env_python(self, suite: str, override: str | None = None) -> str | None:
        """The interpreter suite ``suite`` runs in: ``override``, else $MAIL_ENV_PYTHON, else the
        one its plugin declares; ``None``: this process."""
        python = override or os.environ.get("MAIL_ENV_PYTHON") or self.get("suites", suite).python
        return None if python in (None, "", "in-process") else python

    def _remote_suite(self, entry: Registered, python: str, config: dict) -> Any:
        """The suite served by a child started with ``python`` (mail_sdk.remote_env); when this
        environment can build the suite too, the child must serve the same frozen scenes."""
        from .protocols import SceneStored
        from .remote_env import RemoteSuite

        try:
            local = self._build(entry, config)
            expect = local.scene_digest() if isinstance(local, SceneStored) else None
        except Exception:  # noqa: BLE001 — e.g. its simulator lives only over there
            expect = None
        return RemoteSuite(entry.name, python, config, expect_digest=expect)

    def _build(self, entry: Registered, config: dict) -> Any:
        kind, name = entry.kind, entry.name
        factory = entry.resolve()
        model = entry.config_model()
        where = f"{SINGULAR[kind]} {name!r} (plugin {entry.plugin!r})"
        args, kwargs = (), config
        if model is not None:
            try:
                args, kwargs = (model.model_validate(config),), {}
            except ValidationError as e:
                raise PluginError(f"{where}: invalid config: {validation_summary(e)}") from None
        try:
            obj = factory(*args, **kwargs)
        except PluginError:
            raise
        except Exception as e:  # noqa: BLE001 — whatever a plugin raises, say whose it is
            raise PluginError(f"{where}: constructor raised {type(e).__name__}: {e}") from e
        problem = protocol_problem(kind, obj)
        if problem:
            raise PluginError(f"{where}: built a {type(obj).__name__}, which {problem}")
        return obj


def _reference(plugin: object) -> tuple[str, bool] | None:
    """``("module:qualname", instantiate)`` by which ``plugin`` is found again elsewhere."""
    if isinstance(plugin, types.ModuleType):
        return plugin.__name__, False
    cls, instantiate = (plugin, False) if isinstance(plugin, type) else (type(plugin), True)
    if "<locals>" in cls.__qualname__ or cls.__module__ == "__main__":
        return None
    return f"{cls.__module__}:{cls.__qualname__}", instantiate


def protocol_problem(kind: str, obj: Any) -> str | None:
    """Why ``obj`` does not satisfy the protocol of ``kind`` (None: it does, or none applies)."""
    from . import protocols as P

    proto, spec = {"policies": (P.Policy, P.PolicySpec), "predictors": (P.Predictor, None),
                   "gates": (P.Gate, None), "envs": (P.Env, P.EnvSpec),
                   "suites": (P.Suite, None)}.get(kind, (None, None))
    if proto is None:
        return None
    missing = [m for m in P.members(proto) if not hasattr(obj, m)]
    if missing:
        return f"is not a {proto.__name__}: it lacks {', '.join(missing)}"
    if spec is not None and not isinstance(obj.spec, spec):
        return f"declares spec of type {type(obj.spec).__name__}, not {spec.__name__}"
    return None


def validation_summary(e: ValidationError, prefix: str = "") -> str:
    """``field.path: message; …`` — how every validation error in the SDK names its fields.

    A misspelt field is the usual root cause of a "missing" one, so unknown fields come first.
    ``prefix`` goes before each path (``"--"`` names command-line flags, ``"policy.config."``
    a nested place).
    """
    def one(err: dict) -> str:
        loc = ".".join(map(str, err["loc"]))
        msg = err["msg"]
        if err["type"] == "extra_forbidden":
            msg = "unknown field"
        elif err["type"] == "missing":
            msg = "required field is missing"
        elif msg.startswith("Value error, "):
            msg = msg[len("Value error, "):]
        if not err["type"].startswith(("extra_forbidden", "missing", "value_error")) and \
                isinstance(err.get("input"), (str, int, float)):
            msg += f" (got {err['input']!r})"
        return f"{prefix}{loc}: {msg}" if loc or prefix else msg

    errs = sorted(e.errors(), key=lambda x: x["type"] != "extra_forbidden")
    return "; ".join(one(err) for err in errs)


def load_config(path: str | os.PathLike) -> dict[str, Any]:
    """A plugin's config from a YAML file (``--config``): a mapping, or empty.

    Raises:
        PluginError: naming the file and what is wrong with it.
    """
    import yaml

    try:
        with open(path, encoding="utf-8") as f:
            data = yaml.safe_load(f)
    except OSError as e:
        raise PluginError(f"cannot read config file {str(path)!r}: {e.strerror}") from None
    except UnicodeDecodeError as e:
        raise PluginError(f"config file {str(path)!r} is not UTF-8 text ({e.reason})") from None
    except yaml.YAMLError as e:
        where = getattr(e, "problem_mark", None)
        at = f" (line {where.line + 1})" if where else ""
        raise PluginError(f"config file {str(path)!r} is not valid YAML{at}: "
                          f"{getattr(e, 'problem', None) or e}") from None
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise PluginError(f"config file {str(path)!r} must hold a mapping of config fields, "
                          f"not a {type(data).__name__}")
    return data


_manager: PluginManager | None = None


def get_manager() -> PluginManager:
    """The process-wide manager, created from the environment on first use."""
    global _manager
    if _manager is None:
        _manager = PluginManager.from_environ()
    return _manager


def set_manager(manager: PluginManager | None) -> None:
    """Replace the process-wide manager (tests: a fresh one each)."""
    global _manager
    _manager = manager


def make_policy(name: str, /, **config: Any):
    return get_manager().make("policies", name, **config)


def make_predictor(name: str, /, **config: Any):
    return get_manager().make("predictors", name, **config)


def make_gate(name: str, /, **config: Any):
    return get_manager().make("gates", name, **config)


def make_env(name: str, /, **config: Any):
    return get_manager().make("envs", name, **config)


def make_suite(name: str, /, **config: Any):
    return get_manager().make("suites", name, **config)
