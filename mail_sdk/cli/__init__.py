"""The ``mail`` command. Each subcommand lives in its own module with ``add_parser(sub)``."""

from __future__ import annotations

import argparse
import importlib
import sys

# Subcommand modules, in the order ``mail --help`` lists them.
COMMANDS = ["demo", "plugins", "check", "serve", "run", "report", "video", "demos", "train", "scenes"]


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="mail", description="MAIL-Bench and MINT: VLA policies under mid-task camera loss.")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name in COMMANDS:
        importlib.import_module(f"mail_sdk.cli.{name}").add_parser(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    from ..bench.store import StoreError

    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    except StoreError as e:  # a damaged or unreadable store found mid-command: one line
        print(f"mail {args.command}: {e}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
