"""``mail check policy|predictor|gate NAME [--config FILE]``."""

from __future__ import annotations

from .. import check as C
from ..plugins import PluginError, get_manager, load_config

KIND = {"policy": ("policies", C.POLICY_CHECKS),
        "predictor": ("predictors", [C.check_predictor_contract]),
        "gate": ("gates", [C.check_gate_contract])}


def add_parser(sub) -> None:
    p = sub.add_parser("check", help="exercise a plugin with every availability pattern")
    p.add_argument("kind", choices=sorted(KIND))
    p.add_argument("name", help="registered plugin name (see `mail plugins`)")
    p.add_argument("--config", help="YAML file with the plugin's config")
    p.set_defaults(func=run)


def run(args) -> int:
    kind, checks = KIND[args.kind]
    try:
        config = load_config(args.config) if args.config else {}
    except PluginError as e:
        print(f"FAIL config: {e}")
        return 1
    try:
        obj = get_manager().make(kind, args.name, **config)
    except PluginError as e:
        print(f"FAIL make: {e}")
        return 1
    results = C.run_checks(obj, checks)
    for r in results:
        print(f"{'ok  ' if r.ok else 'FAIL'} {r.name}{': ' + r.message if r.message else ''}")
    ok = all(r.ok for r in results)
    print(f"{args.kind} {args.name!r}: {'all checks passed' if ok else 'checks failed'}")
    return 0 if ok else 1
