"""``mail scenes build|verify|list SUITE``: the frozen scenes of a suite (paper §3.2).

Registered by mail-robosuite through ``register_commands``; it serves every installed
:class:`~mail_robosuite.suites.DataSuite` (the embedded suite, RoboCasa365).
"""

from __future__ import annotations

import sys


def add_parser(sub) -> None:
    p = sub.add_parser("scenes", help="build, verify or list a suite's frozen scenes")
    ssub = p.add_subparsers(dest="action", required=True, metavar="ACTION")

    b = ssub.add_parser("build", help="freeze every scene once (settled state, model, metadata)")
    b.add_argument("suite")
    b.add_argument("--out", help="directory holding suites' stores (store = OUT/SUITE); "
                   "default: $MAIL_SCENES_DIR, the package (shipped suites) or ~/.cache")
    b.add_argument("--task", action="append", help="only this task (repeatable)")
    b.add_argument("--force", action="store_true", help="replace existing scenes")
    b.add_argument("--missing", action="store_true",
                   help="build only the tasks not built yet (e.g. a setup script run again)")
    b.set_defaults(func=run_build)

    v = ssub.add_parser("verify", help="check every scene file against its content hash")
    v.add_argument("suite")
    v.add_argument("--scenes-dir", help="directory holding suites' stores")
    v.add_argument("--rebuild", action="store_true",
                   help="also re-freeze each task's bench scenes and compare bytes")
    v.add_argument("--task", action="append", help="with --rebuild: only this task")
    v.set_defaults(func=run_verify)

    ls = ssub.add_parser("list", help="tasks, horizons, categories, cameras and scene counts")
    ls.add_argument("suite")
    ls.set_defaults(func=run_list)
    for action in (b, v, ls):
        action.add_argument("--env-python", metavar="PYTHON",
                            help="run this command in the suite's own environment, e.g. "
                                 ".venv-robosuite/bin/python")


def _forwarded(run):
    """``--env-python``: the command runs in that interpreter, where the simulator lives."""

    def wrapper(args) -> int:
        from mail_sdk.plugins import PluginError, get_manager
        from mail_sdk.remote_env import forward_command

        try:
            python = get_manager().env_python(args.suite, args.env_python)
        except PluginError as e:
            print(f"error: {e}", file=sys.stderr)
            return 2
        return forward_command(python, args.argv) if python else run(args)

    return wrapper


def _suite(name: str):
    """The installed suite ``name`` if it is a DataSuite (frozen scenes of this backend)."""
    from mail_sdk.plugins import PluginError, make_suite

    from .suites import DataSuite

    try:
        suite = make_suite(name)
    except PluginError as e:
        print(f"error: {e}", file=sys.stderr)
        return None
    if not isinstance(suite, DataSuite):
        print(f"error: suite {name!r} does not keep frozen scenes of a robosuite-based backend "
              f"(it is a {type(suite).__name__})", file=sys.stderr)
        return None
    return suite


@_forwarded
def run_build(args) -> int:
    from .scenes import SceneError, build_scenes

    suite = _suite(args.suite)
    if suite is None:
        return 2
    data = suite.data
    try:
        freezer = suite.freezer()
        root = build_scenes(data, freezer, args.out, tasks=args.task, force=args.force,
                            missing=args.missing, versions=freezer.versions())
    except (SceneError, RuntimeError, LookupError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 1
    print(f"scenes of {data.name!r} written to {root}")
    return 0


@_forwarded
def run_verify(args) -> int:
    from mail_sdk.protocols import Scene

    from .scenes import SceneStore
    from .suites import scene_seed

    suite = _suite(args.suite)
    if suite is None:
        return 2
    data = suite.data
    store = SceneStore.open(data, args.scenes_dir)
    problems = store.verify()
    if not problems and args.rebuild:
        freezer = suite.freezer()
        try:
            for task in args.task or data.task_names:
                freeze = freezer(task)
                for i in range(data.n_bench):
                    sc = Scene(suite=data.name, task=task, index=i, split="bench",
                               seed=scene_seed(data.name, task, "bench", i))
                    if freeze("bench", i, sc.seed).state != store.state(sc):
                        problems.append(f"{task} bench scene {i}: re-frozen state differs "
                                        f"from {store.root / task / 'bench.bin.gz'}")
                print(f"{task}: re-froze {data.n_bench} bench scenes")
        finally:
            freezer.close()
    for p in problems:
        print(f"FAIL {p}")
    n = sum(data.n_scenes(s) for s in ("bench", "train")) * len(data.tasks)
    verdict = f"all {n} scenes verified" if not problems else f"{len(problems)} problem(s)"
    print(f"{data.name}: {verdict} ({store.root})")
    return 0 if not problems else 1


@_forwarded
def run_list(args) -> int:
    suite = _suite(args.suite)
    if suite is None:
        return 2
    data = suite.data
    print(f"{data.name} ({data.backend}, {data.robot}, {data.control_hz:g} Hz, "
          f"{data.image_size}² images): {data.n_bench} bench + {data.n_train} train scenes/task")
    for t in data.tasks:
        cams = ", ".join(f"{c}={r.value}" for c, r in t.cameras.items())
        print(f"  {t.name:28s} horizon {t.horizon:5d}  {t.category:24s} {cams}")
    return 0
