"""The shipped checkpoints are what their manifests say, and the project's commands remake them.

    python scripts/checkpoints.py verify
        For each shipped checkpoint (the reference policy's base / clean-ft / mvft, the tiny world
        model): the file's sha256 and its weights digest against the manifest beside it, and the
        manifest's recipe (command, seed, steps, demonstrations, data digest). Seconds.

    python scripts/checkpoints.py reproduce [--demos FILE] [--work DIR] [--only NAME ...]
        Re-runs the recipes into DIR (never over the shipped files): `mail record-demos` with the
        recorded arguments unless --demos gives the file, checking its sha256; then `mail train`
        and `mail world-model train` with the recorded commands, comparing every weights digest.
        Costs what the manifests' wall times say (about 16 min of recording, 28 min of reference
        training and 13 min of world-model training on 2 shared cores). Exit status 1 on any
        mismatch.

Training is bounded by steps and deterministic on the CPU for a given torch build and thread
count (both recorded); another build or thread count may change the bits, which `reproduce`
reports as a mismatch rather than hiding.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import shlex
import subprocess
import sys
import time
from pathlib import Path


def shipped() -> dict[str, Path]:
    """Name → checkpoint file of everything this repository ships."""
    from mail_persistworld.tiny import SHIPPED_CHECKPOINT
    from mail_reference import CHECKPOINT_DIR, SHIPPED

    out = {f"reference/{n}": CHECKPOINT_DIR / f"{n}.pt" for n in SHIPPED}
    out["world-model/tiny"] = SHIPPED_CHECKPOINT
    return out


def recipe(name: str, rec: dict) -> dict:
    """The manifest's recipe in one shape: command, seed, steps, data and weights digests, and
    per demonstrations file its sha256 and the command that recorded it."""
    demos = [(d["sha256"], (d.get("recorded") or {}).get("command")) for d in rec.get("demos") or ()]
    if name.startswith("reference/"):  # `mail train`'s record (seed and steps per stage)
        cfg = rec["train_config"]
        return {"command": rec["command"], "seed": cfg["seed"], "steps": cfg["steps"],
                "threads": cfg["threads"], "data_digest": rec["data_digest"],
                "weights_digest": rec["weights_digest"], "demos": demos or None,
                "wall_s": rec.get("wall_s")}
    return {"command": rec.get("command"), "seed": rec.get("seed"), "steps": rec.get("steps"),
            "threads": rec.get("threads"), "data_digest": rec.get("data_digest"),
            "weights_digest": rec.get("weights_digest"), "demos": demos or None,
            "wall_s": rec.get("train_seconds")}


def weights_digest(name: str, path: Path) -> str:
    from mail_reference.model import weights_digest as digest

    if name.startswith("reference/"):
        from mail_reference.policy import load_checkpoint

        return digest(load_checkpoint(str(path))[0])
    from mail_persistworld.tiny import load_checkpoint

    return digest(load_checkpoint(path)[0])


def verify() -> int:
    bad = 0
    for name, pt in shipped().items():
        rec = json.loads(pt.with_suffix(".json").read_text())
        r = recipe(name, rec)
        sha = hashlib.sha256(pt.read_bytes()).hexdigest()
        problems = [f"the manifest has no {k}" for k, v in r.items() if v is None]
        problems += [f"the manifest does not say how demonstrations {sha[:12]} were recorded"
                     for sha, cmd in r["demos"] or () if not cmd]
        want_sha = rec.get("checkpoint_sha256", rec.get("sha256"))
        if sha != want_sha:
            problems.append(f"file sha256 {sha[:12]} ≠ manifest {str(want_sha)[:12]}")
        got = weights_digest(name, pt)
        if got != r["weights_digest"]:
            problems.append(f"weights {got[:12]} ≠ manifest {str(r['weights_digest'])[:12]}")
        bad += bool(problems)
        print(f"{name:20s} {'ok' if not problems else 'MISMATCH'}  weights {got[:12]}  "
              f"seed {r['seed']}  steps {r['steps']}  threads {r['threads']}  "
              f"demos {','.join(sha[:12] for sha, _ in r['demos'] or ())}  data {str(r['data_digest'])[:12]}")
        print(f"{'':20s} {r['command']}")
        for p in problems:
            print(f"{'':20s} {p}")
    return 1 if bad else 0


def _with(command: str, **options: str | list[str]) -> list[str]:
    """The recorded command with ``--option value`` set where the option first was (else at the
    end), its other occurrences dropped; a list value repeats it, as for several ``--demos``."""
    argv = shlex.split(command)
    for opt, value in options.items():
        flag = "--" + opt.replace("_", "-")
        at = argv.index(flag) if flag in argv else len(argv)
        while flag in argv:
            i = argv.index(flag)
            del argv[i:i + 2]
        argv[at:at] = [a for v in ([value] if isinstance(value, str) else value) for a in (flag, v)]
    return argv


def _run(argv: list[str]) -> float:
    print("$", shlex.join(argv), flush=True)
    t0 = time.perf_counter()
    mail = str(Path(sys.executable).with_name("mail"))
    subprocess.run([mail, *argv[1:]] if argv[0] == "mail" else argv, check=True)
    return time.perf_counter() - t0


def reproduce(demos: list[Path], work: Path, only: list[str]) -> int:
    from mail_reference.demos import dataset_digest

    work.mkdir(parents=True, exist_ok=True)
    targets = {n: p for n, p in shipped().items() if not only or n.split("/")[0] in only}
    recipes = {n: recipe(n, json.loads(p.with_suffix(".json").read_text()))
               for n, p in targets.items()}
    results: list[tuple[str, str, str, str]] = []
    files: dict[str, Path] = {}   # demos sha256 → a file with exactly those bytes
    for d in demos:
        files[dataset_digest(d)] = d
    for r in recipes.values():
        for want, cmd in r["demos"]:
            if want in files:
                continue
            out = work / f"demos-{want[:12]}.hdf5"
            # `mail demos` was the first name of `mail record-demos` (same options).
            cmd = cmd.replace("mail demos ", "mail record-demos ", 1)
            secs = _run(_with(cmd, out=str(out)))
            got = dataset_digest(out)
            results.append(("demonstrations", want[:12], got[:12], f"{secs:.0f} s"))
            files[want] = out   # remade, even if not byte for byte: train on it and compare
    done: set[str] = set()
    for name, r in recipes.items():
        if r["command"] in done:
            continue   # `mail train --stage all` makes all three reference stages at once
        done.add(r["command"])
        src = [str(files[sha]) for sha, _ in r["demos"]]
        if name.startswith("reference/"):
            argv = _with(r["command"], demos=src, out=str(work / "reference"))
        else:
            argv = _with(r["command"], demos=src, out=str(work / Path(targets[name]).name))
        secs = _run(argv)
        for other, o in recipes.items():
            if o["command"] != r["command"]:
                continue
            made = (work / "reference" / f"{other.split('/')[1]}.pt"
                    if other.startswith("reference/") else work / targets[other].name)
            got = weights_digest(other, made)
            results.append((other, o["weights_digest"][:12], got[:12], f"{secs:.0f} s"))
    print("\nwhat          shipped       remade        wall")
    bad = 0
    for what, want, got, secs in results:
        ok = want == got
        bad += not ok
        print(f"{what:20s} {want:13s} {got:13s} {secs:>8s}  {'ok' if ok else 'MISMATCH'}")
    return 1 if bad else 0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    sub.add_parser("verify", help="shipped files against their manifests (seconds)")
    r = sub.add_parser("reproduce", help="re-run the recipes and compare weights digests")
    r.add_argument("--demos", type=Path, action="append", default=[],
                   help="an already recorded demonstrations file (repeatable)")
    r.add_argument("--work", type=Path, default=Path("runs/checkpoints"))
    r.add_argument("--only", nargs="*", default=[], choices=["reference", "world-model"])
    args = ap.parse_args(argv)
    if args.cmd == "verify":
        return verify()
    return reproduce(args.demos, args.work, args.only)


if __name__ == "__main__":
    raise SystemExit(main())
