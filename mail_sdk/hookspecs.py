"""All hook specifications of the SDK, llm-style: the plugin calls back, the host owns the registry.

Each hook is called once per plugin, when the first ``make_*`` or listing needs it, with a
``register(name, factory, *, config=None, description="", python=None)`` callback. ``factory`` is a callable
or a lazy ``"package.module:attr"`` string (imported only by ``make_*``); ``config`` is the
pydantic model its keyword config is validated against (default: ``factory.Config`` if any).
A suite whose simulator lives in its own environment also passes ``python=PATH``, that
environment's interpreter (docs/simulator-environments.md). All plugins' results are collected; a name registered twice is an error naming both plugins.
"""

import pluggy

hookspec = pluggy.HookspecMarker("mail_sdk")
hookimpl = pluggy.HookimplMarker("mail_sdk")


@hookspec
def register_policies(register):
    """Register Policy factories (VLA adapters, reference policies)."""


@hookspec
def register_predictors(register):
    """Register Predictor factories (flow extrapolation, world models)."""


@hookspec
def register_gates(register):
    """Register Gate factories (route-specific reliability checks)."""


@hookspec
def register_envs(register):
    """Register Env backends (simulators, robots)."""


@hookspec
def register_suites(register):
    """Register Suites (task lists with frozen scenes)."""


@hookspec
def register_protocols(register):
    """Register wire protocols for ``mail serve`` (factory ``(served, config) -> server``)."""


@hookspec
def register_commands(register):
    """Register ``mail`` subcommands (factory ``add_parser(subparsers)``, which adds one).

    Called when ``mail`` builds its parser; a plugin's command is listed after the core's.
    """
