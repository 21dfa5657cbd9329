"""``mail record-demos``: record scripted-expert demonstrations on the training scenes (HDF5)."""

from __future__ import annotations

import json
import shlex
import sys
from pathlib import Path


def add_parser(sub) -> None:
    p = sub.add_parser("record-demos", help="record expert demonstrations (all cameras, robomimic HDF5)")
    p.add_argument("--suite", default="embedded")
    p.add_argument("--tasks", help="comma-separated task names (default: all)")
    p.add_argument("--episodes", type=int, default=100, help="successful episodes per task")
    p.add_argument("--max-attempts", type=int, help="training scenes tried per task")
    p.add_argument("--size", type=int, default=64, help="stored frame side (block mean)")
    p.add_argument("--noise-fraction", type=float, default=0.5)
    p.add_argument("--noise-sigma", type=float, default=0.2)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--workers", type=int, default=2, help="processes (one env each)")
    p.add_argument("--out", help="HDF5 path (default: ~/.cache/mail_sdk/demos/<suite>.hdf5)")
    p.set_defaults(func=run)


def run(args) -> int:
    from .demos import DemoConfig, default_path, record

    cfg = DemoConfig(suite=args.suite, tasks=tuple(args.tasks.split(",")) if args.tasks else None,
                     episodes=args.episodes, max_attempts=args.max_attempts, store_size=args.size,
                     noise_fraction=args.noise_fraction, noise_sigma=args.noise_sigma,
                     seed=args.seed, workers=args.workers)
    out = args.out or default_path(args.suite)
    summary = record(cfg, out)
    # The command beside the file: `mail train` copies this record into every checkpoint.
    summary = {"command": "mail " + shlex.join(sys.argv[1:]), **summary}
    Path(out).with_suffix(".json").write_text(json.dumps(summary, indent=2) + "\n")
    print(json.dumps(summary, indent=2))
    return 0
