"""The ``mail`` command. Each subcommand lives in its own module with ``add_parser(sub)``.

The core's subcommands come first; plugins add theirs through ``register_commands``
(``mail scenes`` from mail-robosuite, ``mail train`` and ``mail record-demos`` from
mail-reference), exactly as a third party would.
"""

from __future__ import annotations

import argparse
import importlib
import keyword
import sys

# The core's subcommands, in the order ``mail --help`` lists them; each is the module of that
# name (a Python keyword gets a trailing underscore: ``import`` lives in ``import_.py``).
COMMANDS = ["demo", "plugins", "check", "serve", "run", "report", "import", "video"]


def build_parser() -> argparse.ArgumentParser:
    from ..plugins import PluginError, get_manager

    parser = argparse.ArgumentParser(
        prog="mail", description="MAIL-Bench and MINT: VLA policies under mid-task camera loss.")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name in COMMANDS:
        module = f"{name}_" if keyword.iskeyword(name) else name
        importlib.import_module(f"mail_sdk.cli.{module}").add_parser(sub)
    for name, entry in sorted(get_manager().registry("commands").items()):
        if name in sub.choices:
            print(f"warning: plugin {entry.plugin!r} registers command {name!r}, which the "
                  f"core already has; ignored", file=sys.stderr)
            continue
        try:
            entry.resolve()(sub)
        except PluginError as e:  # one broken plugin must not break `mail`
            print(f"warning: {e}", file=sys.stderr)
        except Exception as e:  # noqa: BLE001
            print(f"warning: command {name!r} of plugin {entry.plugin!r} cannot be added: "
                  f"{type(e).__name__}: {e}", file=sys.stderr)
    return parser


def main(argv: list[str] | None = None) -> int:
    from ..bench.store import StoreError

    args = build_parser().parse_args(argv)
    args.argv = sys.argv[1:] if argv is None else list(argv)  # `--env-python` forwards it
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
