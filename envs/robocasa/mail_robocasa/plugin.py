"""Registers the RoboCasa365 env backend and suite through the ``mail_sdk`` entry point."""

from mail_sdk.hookspecs import hookimpl


@hookimpl
def register_envs(register):
    register("robocasa", "mail_robocasa.env:RoboCasaEnv",
             description="RoboCasa365 kitchens (PandaOmron); runs in .venv-robocasa "
                         "(bash envs/robocasa/setup.sh: robocasa 1.0.1)")


@hookimpl
def register_suites(register):
    register("robocasa365-atomic-seen", "mail_robocasa.suite:RoboCasaSuite",
             description="MAIL-Bench official: 18 RoboCasa365 Atomic-Seen tasks x 50 scenes")
