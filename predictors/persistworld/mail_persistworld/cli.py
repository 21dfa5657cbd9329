"""``mail world-model``: train / evaluate the tiny world model on ``mail record-demos`` files.

``train`` writes the checkpoint and, beside it (``.json``), its manifest: the command, the seed,
steps and thread count, the demonstrations' sha256 and how they were recorded, the digest of
the training samples and of the weights. Training is bounded by ``--steps`` only and
deterministic on the CPU, so re-running the manifest's command on the same demonstrations
gives the same weights digest (``scripts/checkpoints.py reproduce`` does exactly that).
"""

from __future__ import annotations

import hashlib
import json
import shlex
from pathlib import Path


def add_parser(sub) -> None:
    p = sub.add_parser("world-model", help="train / evaluate the tiny world model",
                       description=__doc__.split("\n\n", 1)[1])
    cmd = p.add_subparsers(dest="world_model_command", required=True)
    t = cmd.add_parser("train", help="train on demonstrations; write checkpoint + manifest")
    t.add_argument("--demos", action="append",
                   help="HDF5 from `mail record-demos`, repeatable (default: the suite's cache "
                        "file, as for `mail train`)")
    t.add_argument("--suite", default="embedded", help="suite of the default --demos")
    t.add_argument("--out", help="checkpoint path (default: the shipped checkpoint)")
    t.add_argument("--tasks", help="comma-separated tasks (default: all in the file)")
    t.add_argument("--steps", type=int, default=3000, help="optimizer steps (the only bound)")
    t.add_argument("--threads", type=int, default=1, help="torch threads (part of the recipe: "
                                                          "another count may change the bits)")
    t.add_argument("--seed", type=int, default=0)
    t.set_defaults(func=run_train)
    e = cmd.add_parser("eval", help="held-out PSNR of a checkpoint")
    e.add_argument("--demos", required=True, action="append", help="repeatable")
    e.add_argument("--checkpoint", help="default: the shipped checkpoint")
    e.add_argument("--all", action="store_true",
                   help="every episode of the file, not only the checkpoint's held-out split")
    e.add_argument("--threads", type=int, default=1, help="torch threads (timing)")
    e.set_defaults(func=run_eval)


def run_train(args) -> int:
    import torch
    from mail_reference.demos import default_path, provenance

    from .tiny import SHIPPED_CHECKPOINT, TinyTrainConfig, from_demos, train

    demos = [Path(d) for d in args.demos] if args.demos else [default_path(args.suite)]
    out = Path(args.out) if args.out else SHIPPED_CHECKPOINT
    tasks = args.tasks.split(",") if args.tasks else None
    episodes, groups = from_demos(demos, tasks)
    cfg = TinyTrainConfig(steps=args.steps, threads=args.threads, seed=args.seed)
    ckpt = train(episodes, cfg, out, groups=groups)
    manifest = {
        "checkpoint": out.name,
        "checkpoint_sha256": hashlib.sha256(out.read_bytes()).hexdigest(),
        # Every option spelled out, so the line re-runs as it was meant wherever it is read.
        "command": shlex.join(["mail", "world-model", "train",
                               *[a for d in demos for a in ("--demos", str(d))],
                               "--out", str(out), "--steps", str(cfg.steps),
                               "--threads", str(cfg.threads), "--seed", str(cfg.seed)]
                              + (["--tasks", args.tasks] if args.tasks else [])),
        "seed": cfg.seed, "steps": cfg.steps, "threads": cfg.threads, "torch": torch.__version__,
        "demos": provenance(demos),
        "tasks": sorted(set(groups)),
        "data_digest": ckpt["data_digest"], "weights_digest": ckpt["weights_digest"],
        "views": ckpt["views"], "wrist_slots": ckpt["wrist_slots"], "train": cfg.model_dump(),
        "train_seconds": round(ckpt["seconds"], 1), "final_l1": ckpt["final_l1"],
        "held_out_episodes": ckpt["held_out_episodes"], "held_out_metrics": ckpt["metrics"],
    }
    out.with_suffix(".json").write_text(json.dumps(manifest, indent=2) + "\n")
    print(json.dumps(ckpt["metrics"], indent=2))
    return 0


def run_eval(args) -> int:
    import torch

    from .tiny import SHIPPED_CHECKPOINT, evaluate, from_demos, load_checkpoint

    torch.set_num_threads(args.threads)
    checkpoint = args.checkpoint or SHIPPED_CHECKPOINT
    episodes, _ = from_demos(args.demos)
    _, ckpt = load_checkpoint(checkpoint)
    if not args.all:
        episodes = [episodes[i] for i in ckpt["held_out_episodes"] if i < len(episodes)]
    print(json.dumps(evaluate(episodes, checkpoint), indent=2))
    return 0
