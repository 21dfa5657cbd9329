"""Registers the robosuite backend, the embedded suite, its scripted experts and ``mail scenes``.

Factories are lazy strings: robosuite and MuJoCo are imported only by ``make_*``.
"""

from mail_sdk.hookspecs import hookimpl


@hookimpl
def register_envs(register):
    register("robosuite", "mail_robosuite.robosuite_env:RobosuiteEnv",
             description="robosuite tasks on MuJoCo, CPU offscreen rendering, exact snapshots")


@hookimpl
def register_suites(register):
    register("embedded", "mail_robosuite.suites:EmbeddedSuite",
             description="default: 4 robosuite Panda tasks, CPU, no downloads, frozen scenes "
                         "shipped")
    register("embedded-long", "mail_robosuite.suites:EmbeddedLongSuite",
             description="long robosuite Panda tasks (nut assembly, T_healthy > 100 steps), "
                         "frozen scenes shipped")


@hookimpl
def register_policies(register):
    register("scripted-expert", "mail_robosuite.experts:ScriptedExpert",
             description="privileged scripted expert of each embedded task (demonstrations "
                         "only; needs bind(env))")
    register("blind-expert", "mail_robosuite.experts:BlindExpert",
             description="the scripted expert without object knowledge: every object at the "
                         "centre of its placement range (proprio-only reference)")


@hookimpl
def register_commands(register):
    register("scenes", "mail_robosuite.cli:add_parser",
             description="build, verify or list a suite's frozen scenes")
