"""``mail train``: the reference policy's base checkpoint and the matched fine-tunes.

``--stage all`` runs base → clean-ft → mvft with one command; the two fine-tunes start from
the same base weights with the same data, data order, seed and number of steps, and differ
only in the availability curriculum (paper §5 "Ablation Setup").
"""

from __future__ import annotations

import json
import shlex
import sys
from pathlib import Path


def add_parser(sub) -> None:
    p = sub.add_parser("train", help="train the reference policy (base, clean-ft, mvft)")
    p.add_argument("--stage", choices=["base", "clean-ft", "mvft", "all"], default="all")
    p.add_argument("--demos", action="append",
                   help="HDF5 from `mail record-demos`; repeat to train on several files, e.g. "
                        "one per suite (default: --suite's cache file)")
    p.add_argument("--suite", default="embedded",
                   help="suite of the default --demos and of files that do not name theirs")
    p.add_argument("--tasks", help="comma-separated tasks (default: all in the file)")
    p.add_argument("--cameras", default="robot0_eye_in_hand,agentview",
                   help="cameras the policy uses, in input order (roles from the suite)")
    p.add_argument("--out", default=None,
                   help="output directory (default: the package's shipped checkpoints)")
    p.add_argument("--init", help="base checkpoint for a fine-tune stage")
    p.add_argument("--steps", type=int, default=6000, help="base steps")
    p.add_argument("--ft-steps", type=int, default=2000, help="extra steps of each fine-tune")
    p.add_argument("--batch-size", type=int, default=64)
    p.add_argument("--lr", type=float, default=3e-4)
    p.add_argument("--ft-lr", type=float, default=1e-4)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--ft-seed", type=int, default=1)
    p.add_argument("--curriculum-seed", type=int, default=0)
    p.add_argument("--threads", type=int, default=2)
    p.set_defaults(func=run)


def run(args) -> int:
    from . import CHECKPOINT_DIR
    from .data import train_data_from_demos
    from .demos import default_path, provenance
    from .train import TrainConfig, train

    demos = [Path(d) for d in args.demos] if args.demos else [default_path(args.suite)]
    out = Path(args.out) if args.out else CHECKPOINT_DIR
    cameras = tuple(args.cameras.split(","))
    tasks = tuple(args.tasks.split(",")) if args.tasks else None
    data = train_data_from_demos(demos, cameras, tasks, suite=args.suite)
    command = "mail " + " ".join(shlex.quote(a) for a in sys.argv[1:])
    record = {"command": command, "demos": provenance(demos), "cameras": list(cameras),
              "tasks": sorted(set(tasks or ())) or "all"}
    stages = ["base", "clean-ft", "mvft"] if args.stage == "all" else [args.stage]
    init = args.init
    for stage in stages:
        if stage == "base":
            cfg = TrainConfig(stage="base", steps=args.steps, batch_size=args.batch_size,
                              lr=args.lr, seed=args.seed, threads=args.threads)
        else:
            init = init or str(out / "base.pt")
            cfg = TrainConfig(stage=stage, steps=args.ft_steps, batch_size=args.batch_size,
                              lr=args.ft_lr, warmup=50, seed=args.ft_seed, threads=args.threads,
                              curriculum_seed=args.curriculum_seed, init=init)
        path = out / f"{stage}.pt"
        meta = train(data, cfg, path)
        rec = json.loads(path.with_suffix(".json").read_text())
        rec.update(record)
        path.with_suffix(".json").write_text(json.dumps(rec, indent=2) + "\n")
        print(f"{stage}: wrote {path} ({meta['wall_s']:.0f} s, final L1 {meta['final_l1']:.4f})")
    return 0
