"""``mail run ARMS_FILE``: run (or resume) MAIL-Bench for the arms of a file.

Re-running the same command continues where the last one stopped. Exit status: 0 clean,
1 invalid input, 3 a pre-onset audit divergence was recorded, 4 errored rollouts,
130 interrupted by Ctrl-C, 143 by SIGTERM (timeout, Slurm, docker stop): either way the
summary is printed and the store stays resumable.
"""

from __future__ import annotations

import json
import shlex
import signal
import sys
from pathlib import Path


def add_parser(sub) -> None:
    from ..bench.forks import AUDIT_REPLAY

    p = sub.add_parser("run", help="run or resume MAIL-Bench for the arms in a file",
                       description=__doc__.split("\n\n", 1)[1] if __doc__ else None)
    p.add_argument("arms_file", metavar="ARMS_FILE", help="YAML arms file (see mail_sdk.arms)")
    p.add_argument("--suite", default="embedded", help="registered suite (default: embedded)")
    p.add_argument("--tasks", help="comma-separated task names (default: all)")
    p.add_argument("--scenes", type=int, help="first N bench scenes per task (default: all)")
    p.add_argument("--arms", help="comma-separated arm names from the file (default: all)")
    p.add_argument("--cells", default="all",
                   help="official cells, e.g. W30,B60; 'all' (default) or 'none'")
    p.add_argument("--faults", action="append", default=[], metavar="SCHEDULE",
                   help="auxiliary fault schedule for every arm, e.g. 'blackout:wrist@0.3' or "
                        "'stale:all@0.45:delay=16+freeze:wrist@s40' (repeatable; diagnostic)")
    p.add_argument("--seed", type=int, default=0, help="run seed (default: 0)")
    p.add_argument("--workers", type=int,
                   help="worker processes (default: number of cores; 0: run in this process); "
                        "lockstep: rollouts driven at once")
    p.add_argument("--backend", choices=("local", "lockstep", "ray"), default="local",
                   help="local: a process pool; lockstep: rollouts driven at once by this "
                        "process, envs in child processes, policy queries batched; ray: a "
                        "Ray cluster (default: %(default)s)")
    p.add_argument("--address", help="Ray cluster address (default: start a local cluster)")
    p.add_argument("--policy-gpus", type=float, metavar="G",
                   help="ray: run every arm's policy on GPU hosts of G GPUs each (one host per "
                        "G GPUs of the cluster), rollout workers without a GPU")
    p.add_argument("--gpu-hosts", type=int, metavar="N",
                   help="ray: number of GPU hosts (default: the cluster's GPUs / G)")
    p.add_argument("--gpu-predictors", metavar="NAMES",
                   help="ray: predictor plugins hosted beside the policies, e.g. persistworld "
                        "(world models: loaded once per GPU host)")
    p.add_argument("--store", help="results file (default: runs/<ARMS_FILE stem>-<suite>.sqlite)")
    p.add_argument("--smoke-t-healthy", type=int, metavar="N",
                   help="smoke test: scenes whose healthy rollout failed still get their fault "
                        "rollouts, onsets from an assumed completion step N (eq. 1); flagged in "
                        "the store, never scored (bypasses eq. 2's healthy-success rule)")
    p.add_argument("--retry-errored", action="store_true",
                   help="re-run rollouts recorded as errored (e.g. after a server restart)")
    p.add_argument("--env-python", metavar="PYTHON",
                   help="run the suite's simulator in a child process started with this "
                        "interpreter, e.g. .venv-robosuite/bin/python (default: the one the "
                        "suite declares, else this process)")
    p.add_argument("--audit-replay", type=float, default=AUDIT_REPLAY, metavar="F",
                   help="fraction of the fault rollouts replayed from step 0 and audited against "
                        "the healthy prefix; the others start from the healthy rollout's state "
                        "at T_f (prefix forks). 1 replays every one (default: %(default)s)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    p.set_defaults(func=run)


def _gpu(args):
    from ..bench.execution import GpuPlacement

    if args.policy_gpus is None:
        if args.gpu_hosts is not None or args.gpu_predictors:
            raise ValueError("--gpu-hosts and --gpu-predictors need --policy-gpus")
        return None
    if args.backend != "ray":
        raise ValueError("--policy-gpus needs --backend ray")
    names = tuple(n.strip() for n in (args.gpu_predictors or "").split(",") if n.strip())
    return GpuPlacement(gpus=args.policy_gpus, hosts=args.gpu_hosts, predictors=names)


def _cells(text: str):
    from ..types import CELLS, Cell

    t = text.strip().lower()
    if t == "all":
        return CELLS
    if t == "none":
        return ()
    return tuple(Cell.parse(c.strip()) for c in text.split(",") if c.strip())


class _Terminated:
    """While installed, SIGTERM ends the run as Ctrl-C does (once; later ones are ignored
    while the run winds down and writes its summary)."""

    def __init__(self):
        self.received = False

    def __enter__(self):
        self._previous = signal.signal(signal.SIGTERM, self._handle)
        return self

    def __exit__(self, *exc):
        signal.signal(signal.SIGTERM, self._previous)

    def _handle(self, signum, frame):  # noqa: ARG002
        if not self.received:
            self.received = True
            raise KeyboardInterrupt


def run(args) -> int:
    with _Terminated() as term:
        try:
            code = _run(args)
        except KeyboardInterrupt:  # before the run got going: nothing ran, nothing stored
            print("interrupted before the run started", file=sys.stderr)
            code = 130
        return 128 + signal.SIGTERM if term.received and code == 130 else code


def _run(args) -> int:
    from pydantic import ValidationError

    from ..arms import ArmsError, check_arms, load_arms
    from ..schedules import FaultError, FaultSchedule
    from ..bench.protocol import BenchConfig, BenchError, run_bench
    from ..bench.store import ResultsStore, StoreError
    from ..plugins import PluginError, get_manager, validation_summary

    try:
        arms = load_arms(args.arms_file)
        if args.arms:
            want = [a.strip() for a in args.arms.split(",") if a.strip()]
            names = [a.name for a in arms]
            unknown = [w for w in want if w not in names]
            if unknown:
                raise ArmsError(f"{args.arms_file}: no arm named {unknown}; arms: {names}")
            arms = [a for a in arms if a.name in want]
        check_arms(arms)
        faults = tuple(FaultSchedule.parse(f).name for f in args.faults)
        config = BenchConfig(
            suite=args.suite, scenes=args.scenes, cells=_cells(args.cells), faults=faults,
            tasks=tuple(t.strip() for t in args.tasks.split(",")) if args.tasks else None,
            seed=args.seed, backend=args.backend, workers=args.workers, address=args.address,
            gpu=_gpu(args), retry_errored=args.retry_errored, smoke_t_healthy=args.smoke_t_healthy,
            env_python=args.env_python, audit_replay=args.audit_replay)
        store_path = Path(args.store or f"runs/{Path(args.arms_file).stem}-{args.suite}.sqlite")
        from ..logs import route_library_logs  # simulator warnings: beside the store

        log = store_path.with_suffix(".log")
        with ResultsStore(store_path) as store, route_library_logs(log):
            summary = run_bench(arms, store, config, manager=get_manager(),
                                progress=not args.no_progress and sys.stderr.isatty(),
                                command=shlex.join(sys.argv))
    except ValidationError as e:  # of the options: name the flags
        print(f"error: {validation_summary(e, prefix='--')}", file=sys.stderr)
        return 1
    except (ArmsError, FaultError, BenchError, StoreError, PluginError, ValueError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 1
    if args.json:
        print(json.dumps(summary.to_json(), indent=2))
    else:
        print(summary.format())
        print(f"store: {store_path}  ({summary.ran} rollouts run this time, "
              f"{summary.wall_s:.1f} s" + (f"; library messages in {log})" if log.exists()
                                             else ")"))
    if summary.interrupted:
        print("interrupted: re-run the same command to resume", file=sys.stderr)
    return summary.exit_code
