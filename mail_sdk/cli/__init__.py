"""The ``mail`` command. Each subcommand lives in its own module with ``add_parser(sub)``."""

from __future__ import annotations

import argparse
import importlib
import keyword
import sys

# Subcommands, in the order ``mail --help`` lists them; each is the module of that name
# (a Python keyword gets a trailing underscore: ``import`` lives in ``import_.py``).
COMMANDS = ["demo", "plugins", "check", "serve", "run", "report", "import", "video", "demos",
            "train", "scenes"]


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="mail", description="MAIL-Bench and MINT: VLA policies under mid-task camera loss.")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name in COMMANDS:
        module = f"{name}_" if keyword.iskeyword(name) else name
        importlib.import_module(f"mail_sdk.cli.{module}").add_parser(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
