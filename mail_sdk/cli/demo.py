"""``mail demo``: the four standard arms on the embedded suite, scored with intervals.

It is ``mail run`` on the packaged arms file (Base, Clean FT + prediction, Missing-view FT,
MINT) followed by ``mail report``: the main table and the paired intervals are printed and a
self-contained HTML report is written. Re-running resumes. The default subset (4 scenes per
task) took 6 min 42 s on 2 cores; ``--full`` runs every bench scene of every task (38 min 49 s).
"""

from __future__ import annotations

import argparse
from importlib import resources

DEMO_SCENES = 4
# Where each plugin the demo names comes from (folders of this repository).
PROVIDERS = {("suites", "embedded"): "mail-robosuite[embedded]  (envs/robosuite)",
             ("policies", "reference"): "mail-reference  (policies/reference)",
             ("predictors", "flow"): "mail-flow  (predictors/flow)",
             ("predictors", "tiny-world-model"): "mail-persistworld[tiny]  "
                                                 "(predictors/persistworld)",
             ("gates", "flow"): "mail-gates  (gates)",
             ("gates", "world-model"): "mail-gates  (gates)"}


def arms_file() -> str:
    """The packaged standard arms of the embedded suite (examples/arms/embedded.yaml links here)."""
    return str(resources.files("mail_sdk") / "data" / "arms" / "embedded.yaml")


def add_parser(sub) -> None:
    p = sub.add_parser("demo", help="run the four standard arms on the embedded suite and report",
                       description=__doc__.split("\n\n", 1)[1])
    p.add_argument("--tasks", help="comma-separated embedded tasks (default: all)")
    p.add_argument("--scenes", type=int, default=DEMO_SCENES,
                   help=f"bench scenes per task (default: {DEMO_SCENES})")
    p.add_argument("--full", action="store_true", help="every bench scene of every task")
    p.add_argument("--workers", type=int, help="worker processes (default: number of cores)")
    p.add_argument("--store", default="runs/demo.sqlite", help="results store (default: %(default)s)")
    p.add_argument("--html", default=None, help="HTML report path (default: STORE with .html)")
    p.add_argument("--resamples", type=int, default=10_000, help="bootstrap resamples")
    p.set_defaults(func=run)


def missing_plugins(manager=None) -> list[str]:
    """What the demo needs that is not installed, one line each with its distribution."""
    from ..arms import load_arms
    from ..plugins import SINGULAR, get_manager

    m = manager or get_manager()
    needed = {("suites", "embedded")}
    for arm in load_arms(arms_file()):
        needed.add(("policies", arm.policy.name))
        for _, route in arm.routes.items():
            needed |= {("predictors", route.predictor.name), ("gates", route.gate.name)}
    return [f"{SINGULAR[kind]} {name!r}: "
            f"{PROVIDERS.get((kind, name), 'not installed')}"
            for kind, name in sorted(needed) if name not in m.registry(kind)]


def run(args) -> int:
    import sys

    from . import report as report_cmd
    from . import run as run_cmd

    missing = missing_plugins()
    if missing:
        print("error: `mail demo` needs plugins that are not installed:\n  "
              + "\n  ".join(missing) + "\ninstall everything it needs with `bash "
              "scripts/setup.sh`, or into your own environment: pip install -e "
              "'.[demo]' -e 'envs/robosuite[embedded]' -e policies/reference -e "
              "predictors/flow -e 'predictors/persistworld[tiny]' -e gates", file=sys.stderr)
        return 2

    scenes = None if args.full else args.scenes
    run_args = argparse.Namespace(
        arms_file=arms_file(), suite="embedded", tasks=args.tasks, scenes=scenes, arms=None,
        cells="all", faults=[], seed=0, workers=args.workers, backend="local", address=None,
        store=args.store, retry_errored=False, smoke_t_healthy=None, no_progress=False,
        json=False)
    code = run_cmd.run(run_args)
    if code not in (0, 4):  # 4: some rollouts errored — still report (they are excluded)
        return code
    common = dict(store=args.store, arms=None, base="Base", ladder=True, pair=None,
                  resamples=args.resamples, seed=0, run_seed=None, no_figures=False,
                  figures=None, figure_prefix="mail")
    html = args.html or str(args.store).rsplit(".", 1)[0] + ".html"
    report_cmd.run(argparse.Namespace(**common, format="md", output=None, no_tasks=True))
    report_cmd.run(argparse.Namespace(**common, format="html", output=html, no_tasks=False))
    print(f"HTML report: {html}")
    return code
