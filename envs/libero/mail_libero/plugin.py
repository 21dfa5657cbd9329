"""Registers the LIBERO suites and their scripted expert through the ``mail_sdk`` entry point.

The suites declare their interpreter, ``.venv-libero`` of this checkout (built by
``bash envs/libero/setup.sh``): from the harness's environment every ``make_suite``,
``mail run`` and ``mail scenes`` reaches LIBERO's robosuite 1.4 in a child process.
"""

from pathlib import Path

from mail_sdk.hookspecs import hookimpl

from .suite import SUITES

ENV_PYTHON = Path(__file__).resolve().parents[3] / ".venv-libero" / "bin" / "python"


@hookimpl
def register_suites(register):
    for name, cls in SUITES.items():
        register(name, f"mail_libero.suite:{cls.__name__}", python=ENV_PYTHON,
                 description=f"LIBERO {name}: every task x its 50 official initial states "
                             "(robosuite 1.4, in .venv-libero)")


@hookimpl
def register_policies(register):
    register("libero-expert", "mail_libero.expert:LiberoExpert",
             description="privileged scripted expert of LIBERO pick-and-place tasks "
                         "(reads object poses; never a benchmark arm)")
