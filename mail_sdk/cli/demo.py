"""``mail demo``: the four standard arms on the embedded suite, scored with intervals.

It is ``mail run`` on the packaged arms file (Base, Clean FT + prediction, Missing-view FT,
MINT) followed by ``mail report``: the main table and the paired intervals are printed and a
self-contained HTML report is written. Re-running resumes. The default subset (2 scenes per
task, 266 rollouts) took 1 min 19 s on a quiet 2-core machine; a slow 2-core machine has
taken ~4.5× as long, so it is sized to stay within a quarter of an hour there. ``--scenes N``
runs more, ``--full`` every bench scene of every task (15 min 28 s on the quiet machine;
budget ~70 min on a slow one). ``--long`` adds the long task (suite ``embedded-long``) in a
store of its own, and reports both stores as one suite (``--full --long``: 20 min 30 s).
"""

from __future__ import annotations

from importlib import resources

DEMO_SCENES = 2
# Where each plugin the demo names comes from (folders of this repository).
PROVIDERS = {("suites", "embedded"): "mail-robosuite[embedded]  (envs/robosuite)",
             ("suites", "embedded-long"): "mail-robosuite[embedded]  (envs/robosuite)",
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
    p.add_argument("--long", action="store_true",
                   help="add the long tasks (suite embedded-long, where the flow tenancy and "
                        "the world model's generation cap act), run into STORE-long.sqlite "
                        "and reported with the embedded suite as one")
    p.add_argument("--workers", type=int, help="worker processes (default: number of cores)")
    p.add_argument("--store", default="runs/demo.sqlite", help="results store (default: %(default)s)")
    p.add_argument("--html", default=None, help="HTML report path (default: STORE with .html)")
    p.add_argument("--resamples", type=int, default=10_000, help="bootstrap resamples")
    p.set_defaults(func=run)


def long_store(store: str) -> str:
    """Where ``--long`` keeps the long tasks' rollouts (a store holds one suite)."""
    stem, dot, ext = str(store).rpartition(".")
    return f"{stem}-long.{ext}" if dot else f"{store}-long"


def missing_plugins(manager=None, long: bool = False) -> list[str]:
    """What the demo needs that is not installed, one line each with its distribution."""
    from ..arms import load_arms
    from ..plugins import SINGULAR, get_manager

    m = manager or get_manager()
    needed = {("suites", "embedded")} | ({("suites", "embedded-long")} if long else set())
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

    missing = missing_plugins(long=args.long)
    if missing:
        print("error: `mail demo` needs plugins that are not installed:\n  "
              + "\n  ".join(missing) + "\ninstall everything it needs with `bash "
              "scripts/setup.sh`, or into your own environment: pip install -e "
              "'.[demo]' -e 'envs/robosuite[embedded]' -e policies/reference -e "
              "predictors/flow -e 'predictors/persistworld[tiny]' -e gates", file=sys.stderr)
        return 2

    # Through the real `mail run` / `mail report` parsers: every default is theirs, so the
    # demo cannot drift from the commands it stands for.
    from . import build_parser

    parse = build_parser().parse_args
    common = [] if args.full else ["--scenes", str(args.scenes)]
    common += ["--workers", str(args.workers)] if args.workers is not None else []
    runs = [["run", arms_file(), "--suite", "embedded", "--store", args.store, *common]
            + (["--tasks", args.tasks] if args.tasks else [])]
    if args.long:
        runs.append(["run", arms_file(), "--suite", "embedded-long",
                     "--store", long_store(args.store), *common])
    code = 0
    for argv in runs:
        code = max(code, run_cmd.run(parse(argv)))
        if code not in (0, 4):  # 4: some rollouts errored — still report (they are excluded)
            return code
    html = args.html or str(args.store).rsplit(".", 1)[0] + ".html"
    report = ["report", *[argv[argv.index("--store") + 1] for argv in runs], "--base", "Base",
              "--ladder", "--resamples", str(args.resamples)]
    report_cmd.run(parse([*report, "--no-tasks"]))
    report_cmd.run(parse([*report, "--format", "html", "--output", html]))
    print(f"HTML report: {html}")
    return code
