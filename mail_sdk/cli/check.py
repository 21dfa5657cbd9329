"""``mail check policy|predictor|gate NAME [--config FILE] [--suite SUITE [--arm FILE:ARM]]``."""

from __future__ import annotations

import yaml

from .. import check as C
from ..plugins import PluginError, get_manager

KIND = {"policy": ("policies", C.POLICY_CHECKS),
        "predictor": ("predictors", [C.check_predictor_contract]),
        "gate": ("gates", [C.check_gate_contract])}


def add_parser(sub) -> None:
    p = sub.add_parser("check", help="exercise a plugin with every availability pattern")
    p.add_argument("kind", choices=sorted(KIND))
    p.add_argument("name", help="registered plugin name (see `mail plugins`)")
    p.add_argument("--config", help="YAML file with the plugin's config")
    p.add_argument("--suite", help="policy: also check its cameras (names, roles, sizes), "
                                   "action and proprio against every task of this suite")
    p.add_argument("--tasks", help="with --suite: comma-separated tasks (default: all)")
    p.add_argument("--arm", metavar="ARMS_FILE:ARM",
                   help="with --suite: take the policy, its config and the per-task camera "
                        "mapping from this arm (NAME is then the arm's policy)")
    p.add_argument("--no-render", action="store_true",
                   help="with --suite: compare specs only (no scene rendered, no act())")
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


def run(args) -> int:
    kind, checks = KIND[args.kind]
    if (args.suite or args.arm) and args.kind != "policy":
        raise SystemExit("mail check: --suite and --arm check a policy")
    config, cameras = {}, None
    if args.config:
        with open(args.config) as f:
            config = yaml.safe_load(f) or {}
    if args.arm:
        arm = _arm(args.arm)
        if arm.policy.name != args.name:
            raise SystemExit(f"mail check: arm {arm.name!r} runs policy {arm.policy.name!r}, "
                             f"not {args.name!r}")
        config, cameras = {**arm.policy.config, **config}, arm.cameras
    try:
        obj = get_manager().make(kind, args.name, **config)
        suite = get_manager().make("suites", args.suite) if args.suite else None
    except PluginError as e:
        print(f"FAIL make: {e}")
        return 1
    results = C.run_checks(obj, checks)
    if suite is not None and all(r.ok for r in results):
        tasks = [t.strip() for t in args.tasks.split(",")] if args.tasks else None
        results += C.check_suite(obj, suite, tasks=tasks, render=not args.no_render,
                                 cameras=cameras)
    for r in results:
        print(f"{'ok  ' if r.ok else 'FAIL'} {r.name}{': ' + r.message if r.message else ''}")
    ok = all(r.ok for r in results)
    print(f"{args.kind} {args.name!r}: {'all checks passed' if ok else 'checks failed'}")
    return 0 if ok else 1
