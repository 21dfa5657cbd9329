"""``mail check policy|predictor|gate|env|suite NAME [--config FILE]``.

Every finding is one ``ok`` / ``FAIL`` line, never a traceback: a constructor that raises and a
plugin that raises inside a check are findings too.
"""

from __future__ import annotations

import yaml

from .. import check as C
from ..plugins import PluginError, get_manager

KIND = {"policy": ("policies", C.POLICY_CHECKS),
        "predictor": ("predictors", [C.check_predictor_contract]),
        "gate": ("gates", [C.check_gate_contract]),
        "env": ("envs", C.ENV_CHECKS),
        "suite": ("suites", [C.check_suite_contract])}


def add_parser(sub) -> None:
    p = sub.add_parser("check", help="exercise a plugin with every availability pattern")
    p.add_argument("kind", choices=sorted(KIND))
    p.add_argument("name", help="registered plugin name (see `mail plugins`)")
    p.add_argument("--config", help="YAML file with the plugin's config")
    p.add_argument("--suite", help="env: the suite whose scene it is reset to")
    p.add_argument("--task", action="append",
                   help="env: the task of that scene (required with env); suite: only this "
                        "task's env is checked (repeatable; default: every task)")
    p.add_argument("--env-python", metavar="PYTHON",
                   help="env / suite: the simulator's interpreter (suite: checked through the "
                        "env boundary; env: the whole check runs there)")
    p.set_defaults(func=run)


def _report(label: str, results: list[C.CheckResult]) -> bool:
    for r in results:
        print(f"{'ok  ' if r.ok else 'FAIL'} {r.name}{': ' + r.message if r.message else ''}")
    ok = all(r.ok for r in results)
    print(f"{label}: {'all checks passed' if ok else 'checks failed'}")
    return ok


def _env_checks(env, suite, task: str, label: str) -> bool:
    spec = next(t for t in suite.tasks if t.name == task)
    try:
        return _report(label, C.run_checks(C.EnvUnderTest(env, suite.scenes(task)[0], spec),
                                           C.ENV_CHECKS))
    finally:
        try:
            env.close()
        except Exception as e:  # noqa: BLE001
            print(f"FAIL close: raised {type(e).__name__}: {e}")


def run(args) -> int:
    from ..remote_env import env_python, forward_command

    if args.kind == "env" and args.suite:
        try:
            python = get_manager().env_python(args.suite, args.env_python)
        except PluginError as e:
            print(f"FAIL make: {e}")
            return 1
        if python:
            return forward_command(python, args.argv)
    with env_python(args.env_python if args.kind == "suite" else None):
        return _run(args)


def _run(args) -> int:
    kind, checks = KIND[args.kind]
    config = {}
    if args.config:
        with open(args.config) as f:
            config = yaml.safe_load(f) or {}
    if args.kind == "env" and (not args.suite or not args.task or len(args.task) != 1):
        print("FAIL arguments: `mail check env` resets the env to a scene: give --suite "
              "SUITE and one --task TASK")
        return 2
    m = get_manager()
    try:
        obj = m.make(kind, args.name, **config)
        suite = m.make("suites", args.suite) if args.kind == "env" and args.suite else None
    except PluginError as e:
        print(f"FAIL make: {e}")
        return 1
    label = f"{args.kind} {args.name!r}"
    if args.kind == "env":
        return 0 if _env_checks(obj, suite, args.task[0], label) else 1
    ok = _report(label, C.run_checks(obj, checks))
    if args.kind == "suite" and ok:
        for task in args.task or [t.name for t in obj.tasks]:
            try:
                env = obj.make_env(task)
            except Exception as e:  # noqa: BLE001
                print(f"FAIL make_env({task!r}): raised {type(e).__name__}: {e}")
                ok = False
                continue
            ok &= _env_checks(env, obj, task, f"{label} task {task!r}")
    return 0 if ok else 1
