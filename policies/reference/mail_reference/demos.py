"""Demonstrations: record scripted-expert episodes with every camera, robomimic-style HDF5.

Recording runs the suite's privileged scripted expert closed-loop (one action per query) on
the *training* scenes (disjoint from the benchmark scenes), renders every camera of the task
at every step and stores the frames downsampled (block mean, exactly what the reference
policy applies at run time: ``mail_reference.preprocess.downsample``). Optional DART-style
noise perturbs the *executed* approach actions of some episodes while the clean expert
action is what is recorded, so the data shows how to recover from small errors.

File layout (robomimic's, with MAIL's identity attributes)::

    data                      attrs: total, env_args (JSON: suite, store_size, cameras, ...)
    data/demo_<i>             attrs: num_samples, task, instruction, scene_index, scene_seed,
                                     split, success, noisy
    data/demo_<i>/obs/<camera>_image    (T, S, S, 3) uint8
    data/demo_<i>/obs/proprio           (T, 9) float64 (eef_pos, eef_quat, gripper_qpos)
    data/demo_<i>/obs/robot0_eef_pos, robot0_eef_quat, robot0_gripper_qpos   (robomimic keys)
    data/demo_<i>/actions               (T, 7) float64, the expert's action at each frame
    data/demo_<i>/rewards, dones        (T,)
    mask/<task>                         names of that task's demos

Datasets are not shipped; they live under ``~/.cache/mail_sdk/demos`` (or ``--out``).
"""

from __future__ import annotations

import hashlib
import json
import os
import time
from pathlib import Path
from typing import Any, Callable, Iterable, Sequence

import numpy as np
from pydantic import Field

from mail_sdk.types import Frame, FrozenModel, Observation, Provenance

__all__ = ["DemoConfig", "DemoEpisode", "record_episode", "record", "write_hdf5", "load_demos",
           "load_files", "dataset_digest", "default_path", "contents", "provenance"]


def default_path(suite: str) -> Path:
    root = Path(os.environ.get("MAIL_DEMOS_DIR", Path.home() / ".cache" / "mail_sdk" / "demos"))
    return root / f"{suite}.hdf5"


class DemoConfig(FrozenModel):
    """What ``mail record-demos`` records."""

    suite: str = "embedded"
    tasks: tuple[str, ...] | None = Field(None, description="default: every task of the suite")
    episodes: int = Field(100, gt=0, description="successful episodes per task (training scenes)")
    max_attempts: int | None = Field(None, description="scenes tried per task (default: all)")
    store_size: int = Field(64, gt=0, description="stored frame side (block-mean downsampled)")
    noise_fraction: float = Field(0.5, ge=0, le=1, description="share of episodes with noise")
    noise_sigma: float = Field(0.2, ge=0, description="σ of the executed translation noise")
    noise_phases: tuple[str, ...] = ("approach",)
    seed: int = 0
    workers: int = Field(2, ge=1)


class DemoEpisode(FrozenModel):
    """One recorded episode (arrays by frame)."""

    task: str
    instruction: str
    scene_index: int
    scene_seed: int
    split: str = "train"
    success: bool
    noisy: bool = False
    images: dict[str, np.ndarray] = Field(description="camera → (T, S, S, 3) uint8")
    proprio: np.ndarray
    actions: np.ndarray

    @property
    def length(self) -> int:
        return int(len(self.actions))


def record_episode(env, expert, scene, instruction: str, horizon: int, *, store_size: int = 64,
                   noise_sigma: float = 0.0, noise_phases: Sequence[str] = ("approach",),
                   rng: np.random.Generator | None = None) -> DemoEpisode:
    """Run the privileged expert from ``scene`` until success or ``horizon``, recording frames.

    Args:
        env: an Env with ``privileged()`` (the expert reads it), already built for the task.
        expert: a privileged Policy (``bind`` is called here) with horizon 1 or more; only the
            first action of each chunk is executed (closed loop).
        scene: a training Scene.
        noise_sigma: σ of Gaussian noise added to the executed translation (dims 0:3) while the
            expert's phase is in ``noise_phases``; the recorded action stays clean.
    """
    from .preprocess import downsample

    cams = [c.name for c in env.spec.cameras]
    rng = rng or np.random.default_rng(0)
    expert.bind(env)
    env.reset(scene)
    expert.reset(scene.seed, instruction)
    frames: dict[str, list] = {c: [] for c in cams}
    proprio, actions = [], []
    success = False
    for t in range(horizon):
        images = env.render(cams)
        p = env.proprio()
        obs = Observation(
            frames={c: Frame(camera=c, pixels=images[c], provenance=Provenance.CAMERA, step=t)
                    for c in cams}, proprio=p, instruction=instruction, step=t, query=t)
        chunk = expert.act(obs)
        a = np.asarray(chunk.actions[0], dtype=np.float64)
        for c in cams:
            frames[c].append(downsample(images[c], store_size))
        proprio.append(p)
        actions.append(a)
        executed = a.copy()
        if noise_sigma > 0 and chunk.metadata.get("phase") in noise_phases:
            executed[:3] = np.clip(executed[:3] + rng.normal(0.0, noise_sigma, 3), -1.0, 1.0)
        env.step(executed)
        if env.success():
            success = True
            break
    return DemoEpisode(task=scene.task, instruction=instruction, scene_index=scene.index,
                       scene_seed=scene.seed, split=scene.split, success=success,
                       noisy=noise_sigma > 0, images={c: np.stack(v) for c, v in frames.items()},
                       proprio=np.stack(proprio), actions=np.stack(actions))


def _record_task(args: tuple) -> list[dict]:
    """Worker: record one task's share of training scenes (one env per process)."""
    cfg_json, task, indices = args
    cfg = DemoConfig.model_validate_json(cfg_json)
    from mail_sdk.plugins import make_policy, make_suite

    suite = make_suite(cfg.suite)
    spec = next(t for t in suite.tasks if t.name == task)
    scenes = {s.index: s for s in suite.scenes(task, "train")}
    env = suite.make_env(task)
    expert = make_policy("scripted-expert", chunk=1)
    out = []
    try:
        for i in indices:
            rng = np.random.default_rng([cfg.seed, scenes[i].seed])
            noisy = rng.random() < cfg.noise_fraction
            t0 = time.time()
            ep = record_episode(env, expert, scenes[i], spec.instruction, spec.horizon,
                                store_size=cfg.store_size,
                                noise_sigma=cfg.noise_sigma if noisy else 0.0,
                                noise_phases=cfg.noise_phases, rng=rng)
            out.append({"episode": ep, "wall_s": time.time() - t0})
    finally:
        env.close()
    return out


def record(cfg: DemoConfig, out: str | Path, log: Callable[[str], None] = print) -> dict:
    """Record ``cfg.episodes`` successful episodes per task on training scenes into ``out``.

    Scenes are tried in index order; failed expert episodes are counted and skipped. Work is
    spread over ``cfg.workers`` processes (one env each: offscreen GL contexts of several envs
    in one process cross-contaminate).

    Returns:
        A summary: per task, attempts, successes, frames and wall time; the file's digest.
    """
    import multiprocessing as mp

    from mail_sdk.plugins import make_suite

    suite = make_suite(cfg.suite)
    tasks = cfg.tasks or tuple(t.name for t in suite.tasks)
    t0 = time.time()
    jobs = []
    for task in tasks:
        n_train = len(suite.scenes(task, "train"))
        attempts = min(n_train, cfg.max_attempts or n_train)
        if attempts < cfg.episodes:
            log(f"warning: {task}: only {attempts} training scenes for {cfg.episodes} episodes")
        idx = list(range(attempts))
        # Interleave scenes over workers so each worker needs one env per task.
        share = max(1, cfg.workers)
        for w in range(share):
            part = idx[w::share]
            if part:
                jobs.append((cfg.model_dump_json(), task, part))
    if cfg.workers > 1:
        with mp.get_context("spawn").Pool(cfg.workers) as pool:
            results = pool.map(_record_task, jobs, chunksize=1)
    else:
        results = [_record_task(j) for j in jobs]
    by_task: dict[str, list] = {t: [] for t in tasks}
    for (_, task, _), res in zip(jobs, results):
        by_task[task].extend(res)
    episodes, summary = [], {"tasks": {}}
    for task in tasks:
        res = sorted(by_task[task], key=lambda r: r["episode"].scene_index)
        ok = [r for r in res if r["episode"].success]
        keep = ok[: cfg.episodes]
        episodes.extend(r["episode"] for r in keep)
        summary["tasks"][task] = {
            "attempts": len(res), "successes": len(ok), "success_rate": len(ok) / max(1, len(res)),
            "kept": len(keep), "frames": int(sum(r["episode"].length for r in keep)),
            "mean_length": float(np.mean([r["episode"].length for r in keep])) if keep else 0.0,
            "record_s": round(sum(r["wall_s"] for r in res), 1)}
        log(f"{task}: expert {len(ok)}/{len(res)} successful on training scenes, kept "
            f"{len(keep)} ({summary['tasks'][task]['frames']} frames)")
    env_args = {"suite": cfg.suite, "store_size": cfg.store_size, "config": cfg.model_dump(),
                "cameras": {t: list(episodes_cameras(episodes, t)) for t in tasks}}
    write_hdf5(out, episodes, env_args)
    summary.update(path=str(out), digest=dataset_digest(out), wall_s=round(time.time() - t0, 1))
    Path(out).with_suffix(".json").write_text(json.dumps(summary, indent=2) + "\n")
    return summary


def episodes_cameras(episodes: Iterable[DemoEpisode], task: str) -> tuple[str, ...]:
    for e in episodes:
        if e.task == task:
            return tuple(e.images)
    return ()


def write_hdf5(path: str | Path, episodes: Sequence[DemoEpisode], env_args: dict[str, Any]) -> Path:
    """Write episodes in robomimic's layout (see the module docstring)."""
    import h5py

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".partial")
    with h5py.File(tmp, "w") as f:
        data = f.create_group("data")
        masks: dict[str, list[str]] = {}
        for i, ep in enumerate(episodes):
            name = f"demo_{i}"
            g = data.create_group(name)
            for k in ("task", "instruction", "scene_index", "scene_seed", "split", "success",
                      "noisy"):
                g.attrs[k] = getattr(ep, k)
            g.attrs["num_samples"] = ep.length
            obs = g.create_group("obs")
            for cam, imgs in ep.images.items():
                obs.create_dataset(f"{cam}_image", data=imgs, compression="gzip",
                                   compression_opts=4, chunks=(1,) + imgs.shape[1:])
            obs.create_dataset("proprio", data=ep.proprio)
            obs.create_dataset("robot0_eef_pos", data=ep.proprio[:, 0:3])
            obs.create_dataset("robot0_eef_quat", data=ep.proprio[:, 3:7])
            obs.create_dataset("robot0_gripper_qpos", data=ep.proprio[:, 7:9])
            g.create_dataset("actions", data=ep.actions)
            rewards = np.zeros(ep.length)
            rewards[-1] = float(ep.success)
            g.create_dataset("rewards", data=rewards)
            g.create_dataset("dones", data=(np.arange(ep.length) == ep.length - 1).astype(np.int64))
            masks.setdefault(ep.task, []).append(name)
        data.attrs["total"] = int(sum(e.length for e in episodes))
        data.attrs["env_args"] = json.dumps(env_args, default=str)
        m = f.create_group("mask")
        for task, names in masks.items():
            m.create_dataset(task, data=np.array(names, dtype="S"))
    tmp.replace(path)
    return path


def load_demos(path: str | Path, tasks: Sequence[str] | None = None,
               cameras: Sequence[str] | None = None) -> list[DemoEpisode]:
    """Read episodes written by :func:`write_hdf5`.

    Args:
        tasks: only these tasks (default: all).
        cameras: only these cameras (default: all the file has for each episode).

    Raises:
        FileNotFoundError / ValueError naming the file and what is missing.
    """
    import h5py

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"demonstrations {path}: no such file; record them with "
                                f"`mail record-demos --out {path}`")
    out = []
    with h5py.File(path, "r") as f:
        if "data" not in f:
            raise ValueError(f"demonstrations {path}: no 'data' group (not a robomimic-style file)")
        names = sorted(f["data"], key=lambda n: int(n.split("_")[1]))
        for name in names:
            g = f["data"][name]
            task = str(g.attrs["task"])
            if tasks is not None and task not in tasks:
                continue
            have = [k[: -len("_image")] for k in g["obs"] if k.endswith("_image")]
            want = list(cameras) if cameras is not None else have
            missing = [c for c in want if c not in have]
            if missing:
                raise ValueError(f"demonstrations {path}: {name} (task {task}) has no camera "
                                 f"{missing}; it has {have}")
            out.append(DemoEpisode(
                task=task, instruction=str(g.attrs["instruction"]),
                scene_index=int(g.attrs["scene_index"]), scene_seed=int(g.attrs["scene_seed"]),
                split=str(g.attrs["split"]), success=bool(g.attrs["success"]),
                noisy=bool(g.attrs["noisy"]),
                images={c: g["obs"][f"{c}_image"][()] for c in want},
                proprio=g["obs"]["proprio"][()], actions=g["actions"][()]))
    if tasks is not None:
        found = {e.task for e in out}
        absent = [t for t in tasks if t not in found]
        if absent:
            raise ValueError(f"demonstrations {path}: no episodes of task(s) {absent}")
    return out


def dataset_digest(path: str | Path) -> str:
    """sha256 of the file's bytes (recorded beside checkpoints trained on it)."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def contents(path: str | Path) -> tuple[str | None, tuple[str, ...]]:
    """The suite ``path`` was recorded on (its ``env_args``; None if it does not say) and the
    tasks it holds, without reading any frame."""
    import h5py

    if not Path(path).is_file():
        raise FileNotFoundError(f"demonstrations {path}: no such file; record them with "
                                f"`mail record-demos --out {path}`")
    with h5py.File(path, "r") as f:
        raw = f["data"].attrs.get("env_args") if "data" in f else None
        tasks = tuple(f["mask"]) if "mask" in f else ()
    return (json.loads(raw).get("suite") if raw else None), tasks


def load_files(paths: Sequence[str | Path], tasks: Sequence[str] | None = None,
               cameras: Sequence[str] | None = None) -> list[DemoEpisode]:
    """:func:`load_demos` over several files (e.g. one per suite), in file order; each file
    is asked only for the requested tasks it holds.

    Raises:
        ValueError: a requested task is in none of the files (as load_demos' other errors).
    """
    out = [e for p in paths
           for e in load_demos(p, cameras=cameras,
                               tasks=[t for t in tasks if t in contents(p)[1]] if tasks else None)]
    absent = sorted(set(tasks or ()) - {e.task for e in out})
    if absent:
        raise ValueError(f"demonstrations {', '.join(map(str, paths))}: no episodes of "
                         f"task(s) {absent}")
    return out


def provenance(paths: Sequence[str | Path]) -> list[dict[str, Any]]:
    """What a checkpoint records about each demonstrations file it was trained on: path,
    sha256, and how ``mail record-demos`` made it (the JSON it writes beside the file), so
    ``scripts/checkpoints.py reproduce`` can record it again."""
    out = []
    for path in map(Path, paths):
        made = path.with_suffix(".json")
        out.append({"path": str(path), "sha256": dataset_digest(path),
                    "recorded": json.loads(made.read_text()) if made.is_file() else None})
    return out
