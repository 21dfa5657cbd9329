"""``mail check policy|predictor|gate|env|suite NAME [--config FILE] [--suite SUITE]``.

Every finding is one ``ok`` / ``FAIL`` line, never a traceback: a constructor that raises and a
plugin that raises inside a check are findings too.
"""

from __future__ import annotations

from .. import check as C
from ..plugins import PluginError, get_manager, load_config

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
    p.add_argument("--suite", help="policy: also check its cameras (names, roles, sizes), "
                                   "action and proprio against every task of this suite; "
                                   "env: the suite whose scene it is reset to")
    p.add_argument("--tasks", help="with --suite, or for a suite: comma-separated tasks "
                                   "(default: all; env: exactly one)")
    p.add_argument("--arm", metavar="ARMS_FILE:ARM",
                   help="policy with --suite: take the policy, its config and the per-task "
                        "camera mapping from this arm (NAME is then the arm's policy)")
    p.add_argument("--no-render", action="store_true",
                   help="policy with --suite: compare specs only (no scene rendered, no act())")
    p.add_argument("--env-python", metavar="PYTHON",
                   help="env / suite: the simulator's interpreter (suite: checked through the "
                        "env boundary; env: the whole check runs there)")
    p.set_defaults(func=run)


def _arm(spec: str):
    from ..arms import ArmsError, load_arms

    path, sep, name = spec.rpartition(":")
    if not sep or not path:
        raise SystemExit(f"mail check: --arm {spec!r} must be ARMS_FILE:ARM")
    try:
        arms = {a.name: a for a in load_arms(path)}
    except ArmsError as e:
        raise SystemExit(f"mail check: {e}") from None
    if name not in arms:
        raise SystemExit(f"mail check: {path} has no arm {name!r}; arms: {', '.join(arms)}")
    return arms[name]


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
    tasks = [t.strip() for t in args.tasks.split(",")] if args.tasks else None
    if args.kind == "env" and (not args.suite or not tasks or len(tasks) != 1):
        print("FAIL arguments: `mail check env` resets the env to a scene: give --suite "
              "SUITE and --tasks TASK (one task)")
        return 2
    if args.arm and args.kind != "policy" or args.suite and args.kind not in ("policy", "env"):
        raise SystemExit("mail check: --suite checks a policy or an env, --arm a policy")
    try:
        config = load_config(args.config) if args.config else {}
    except PluginError as e:
        print(f"FAIL config: {e}")
        return 1
    cameras = None
    if args.arm:
        arm = _arm(args.arm)
        if arm.policy.name != args.name:
            raise SystemExit(f"mail check: arm {arm.name!r} runs policy {arm.policy.name!r}, "
                             f"not {args.name!r}")
        config, cameras = {**arm.policy.config, **config}, arm.cameras
    m = get_manager()
    try:
        obj = m.make(kind, args.name, **config)
        suite = m.make("suites", args.suite) if args.suite else None
    except PluginError as e:
        print(f"FAIL make: {e}")
        return 1
    label = f"{args.kind} {args.name!r}"
    if args.kind == "env":
        return 0 if _env_checks(obj, suite, tasks[0], label) else 1
    results = C.run_checks(obj, checks)
    if args.kind == "policy" and suite is not None and all(r.ok for r in results):
        results += C.check_suite(obj, suite, tasks=tasks, render=not args.no_render,
                                 cameras=cameras)
    ok = _report(label, results)
    if args.kind == "suite" and ok:
        for task in tasks or [t.name for t in obj.tasks]:
            try:
                env = obj.make_env(task)
            except Exception as e:  # noqa: BLE001
                print(f"FAIL make_env({task!r}): raised {type(e).__name__}: {e}")
                ok = False
                continue
            ok &= _env_checks(env, obj, task, f"{label} task {task!r}")
    return 0 if ok else 1
