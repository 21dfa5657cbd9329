"""``mail plugins``: what is installed, from which distribution, and what each registers."""

from __future__ import annotations

import json

from ..plugins import KINDS, get_manager


def add_parser(sub) -> None:
    p = sub.add_parser("plugins", help="list installed plugins and what they register")
    p.add_argument("--json", action="store_true", help="machine-readable output")
    p.set_defaults(func=run)


def run(args) -> int:
    m = get_manager()
    versions = m.versions()
    regs = {plugin: {k: [] for k in KINDS} for plugin in versions}
    for kind in KINDS:
        for name, entry in sorted(m.registry(kind).items()):
            regs.setdefault(entry.plugin, {k: [] for k in KINDS})[kind].append(name)
    if args.json:
        print(json.dumps({"plugins": {p: {**versions.get(p, {}), "registers": regs[p]}
                                      for p in regs},
                          "failures": [f.__dict__ for f in m.failures]}, indent=2))
        return 1 if m.failures else 0
    if not regs and not m.failures:
        print("no plugins installed: the core alone registers no simulator, policy, predictor "
              "or gate (install e.g. mail-robosuite and mail-reference; README, \"Installing "
              "the pieces\")")
    for plugin in sorted(regs):
        v = versions.get(plugin, {})
        print(f"{plugin}  ({v.get('distribution') or 'inline'} {v.get('version') or ''})".rstrip())
        for kind in KINDS:
            if regs[plugin][kind]:
                print(f"    {kind}: {', '.join(regs[plugin][kind])}")
    for f in m.failures:
        print(f"FAILED {f.plugin}  ({f.distribution}): {f.error}")
    return 1 if m.failures else 0
