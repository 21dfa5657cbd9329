"""``python -m mail_lerobot save CONFIG.yaml DIR``: the policy a config describes, as a
lerobot checkpoint folder (e.g. the random-init ACT of examples/lerobot/act-tiny.yaml, for
vla-eval's LeRobot bridge). Run it where lerobot is installed (.venv-lerobot)."""

from __future__ import annotations

import argparse
import sys

import yaml

from mail_sdk import PluginError, make_policy


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m mail_lerobot", description=__doc__)
    sub = ap.add_subparsers(dest="command", required=True)
    save = sub.add_parser("save", help="write a config's policy as a lerobot checkpoint")
    save.add_argument("config", help="YAML config of the `lerobot` policy")
    save.add_argument("out", help="checkpoint folder to write")
    args = ap.parse_args(argv)
    with open(args.config) as f:
        config = yaml.safe_load(f) or {}
    try:
        policy = make_policy("lerobot", **config)
    except PluginError as e:
        print(f"mail_lerobot: {e}", file=sys.stderr)
        return 1
    policy.save_pretrained(args.out)
    print(f"saved {config.get('policy_type')} ({policy.spec.weights}) to {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
