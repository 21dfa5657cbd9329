"""A small trainable action-conditioned world model: the CPU default of the world-model route.

It implements the same contract as PersistWorld (eq. 7, eq:wm; :mod:`mail_persistworld.backend`)
at 64×64 per view: from the memory's newest multi-view frame (left, right, wrist) and the one
before it, conditioned on the robot states of those two frames and the next frame's state
(integrated from the executed action chunk exactly as the adapter does at serving time), it
predicts the next multi-view frame one query interval (8 control steps) ahead.

Model: a small encoder-decoder over the 6 stacked input frames (3 views × 2 times, 18
channels), FiLM-conditioned on the 3 normalised states at its two coarsest scales, predicting
a residual on the newest frame (so an untrained model copies the last frame, the baseline it
has to beat). See :func:`build_model` for sizes.

Train and evaluate (demonstrations from ``mail record-demos``)::

    mail world-model train --demos DEMOS.hdf5 --out tiny.pt --steps 3000
    mail world-model eval --demos DEMOS.hdf5 --checkpoint tiny.pt

Training is bounded by steps, never by wall time, and deterministic on the CPU (fixed seed and
thread count, ``torch.use_deterministic_algorithms``): the same command on the same
demonstrations gives the same weights, bit for bit. The shipped checkpoint lives in
``mail_persistworld/checkpoints/tiny-world-model.pt``; the manifest beside it (``.json``) says
which command, seed, demonstrations and data made it and the digest of its weights.
"""

from __future__ import annotations

import hashlib
import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Sequence

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from mail_sdk.plugins import file_key, shared
from mail_sdk.types import Role

from .backend import BackendSpec, BackendUnavailable
from .conditioning import (PoseState, gripper_closure, integrate_deltas, normalize_bound,
                           quat_to_matrix)

__all__ = ["TinyWorldModelBackend", "SHIPPED_CHECKPOINT", "Episode", "TinyTrainConfig",
           "build_model", "make_samples", "train", "evaluate"]

SHIPPED_CHECKPOINT = Path(__file__).parent / "checkpoints" / "tiny-world-model.pt"
SIZE = 64
INTERVAL = 8       # control steps per block: the query interval of Table 5


# -- data -----------------------------------------------------------------------------------------

@dataclass
class Episode:
    """One demonstration: per-camera frames, proprio and actions at every control step.

    Attributes:
        images: camera name → (T, H, W, 3) uint8, upright.
        proprio: (T, P) with the env's proprio layout.
        actions: (T, 7) OSC_POSE delta + gripper, the action executed after frame t.
    """

    images: dict[str, np.ndarray]
    proprio: np.ndarray
    actions: np.ndarray

    @property
    def length(self) -> int:
        return int(self.actions.shape[0])


@dataclass(frozen=True)
class StateLayout:
    """Where the end-effector pose and gripper sit in proprio, and how actions map to poses."""

    eef_pos: tuple[int, int] = (0, 3)
    eef_quat: tuple[int, int] = (3, 7)
    gripper: tuple[int, int] | None = (7, 9)
    quat_order: str = "xyzw"
    position_scale: float = 0.05
    rotation_scale: float = 0.5
    gripper_max_width: float = 0.08

    def pose(self, proprio: np.ndarray) -> PoseState:
        p = np.asarray(proprio, dtype=np.float64)
        grip = (gripper_closure(p[slice(*self.gripper)], self.gripper_max_width)
                if self.gripper is not None else 0.0)
        return PoseState(p[slice(*self.eef_pos)],
                         quat_to_matrix(p[slice(*self.eef_quat)], self.quat_order), grip)


def _resize_stack(frames: np.ndarray, size: int) -> np.ndarray:
    import cv2

    if frames.shape[1:3] == (size, size):
        return frames
    return np.stack([cv2.resize(f, (size, size), interpolation=cv2.INTER_AREA) for f in frames])


@dataclass
class SampleSet:
    """One-interval prediction samples, indexed into per-episode frame stacks (no copies).

    Sample i is episode ``index[i, 0]`` at step t = ``index[i, 1]``: inputs are the frames at
    t − 8 and t, states ``states[i]`` = [s_{t−8}, s_t, ŝ_{t+8}] with ŝ_{t+8} integrated from s_t
    and the actions t … t+7 (:func:`~mail_persistworld.conditioning.integrate_deltas`, exactly
    as the adapter does when serving), the target is the frame at t + 8.
    """

    frames: list[np.ndarray]   # per episode (T, V, S, S, 3) uint8
    index: np.ndarray          # (N, 2) int: episode, t
    states: np.ndarray         # (N, 3, 7) float64, not normalised

    def __len__(self) -> int:
        return int(len(self.index))

    def digest(self) -> str:
        """sha256 of the training samples (frames, sample index, states): the data digest."""
        h = hashlib.sha256()
        for a in (*self.frames, self.index, self.states):
            h.update(np.ascontiguousarray(a).tobytes())
        return h.hexdigest()

    def batch(self, rows: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(inputs (B, 2, V, S, S, 3), states (B, 3, 7), targets (B, V, S, S, 3))."""
        x = np.stack([self.frames[e][[t - INTERVAL, t]] for e, t in self.index[rows]])
        y = np.stack([self.frames[e][t + INTERVAL] for e, t in self.index[rows]])
        return x, self.states[rows], y


def episode_views(ep: Episode, wrist: Sequence[str]) -> list[str]:
    """The model's slot order for one episode: its third-person cameras in file order, then
    the wrist (the adapter's default order, Ctrl-World's exterior 1, exterior 2, wrist)."""
    names = list(ep.images)
    return [n for n in names if n not in wrist] + [n for n in names if n in wrist]


def make_samples(episodes: Sequence[Episode], views: Sequence[str] | None, layout: StateLayout,
                 size: int = SIZE, stride: int = 2, wrist: Sequence[str] = ("robot0_eye_in_hand",)
                 ) -> SampleSet:
    """Samples every ``stride`` steps t with t − 8 ≥ 0 and t + 8 < T (see :class:`SampleSet`).

    Args:
        views: camera names in slot order, or None for each episode's own cameras in
            :func:`episode_views` order (tasks whose second third-person camera differs).
    """
    frames, index, states = [], [], []
    for e_i, ep in enumerate(episodes):
        names = list(views) if views is not None else episode_views(ep, wrist)
        missing = [v for v in names if v not in ep.images]
        if missing:
            raise ValueError(f"episode {e_i}: no frames of cameras {missing} "
                             f"(has {sorted(ep.images)})")
        frames.append(np.stack([_resize_stack(ep.images[v], size) for v in names], axis=1))
        poses = [layout.pose(p) for p in ep.proprio]
        for t in range(INTERVAL, ep.length - INTERVAL, stride):
            nxt = integrate_deltas(poses[t], ep.actions[t:t + INTERVAL],
                                   position_scale=layout.position_scale,
                                   rotation_scale=layout.rotation_scale)[-1]
            index.append((e_i, t))
            states.append(np.stack([poses[t - INTERVAL].vector(), poses[t].vector(),
                                    nxt.vector()]))
    if not index:
        raise ValueError(f"no training samples: episodes must be longer than {2 * INTERVAL} "
                         "steps")
    return SampleSet(frames, np.asarray(index), np.stack(states))


# -- model ----------------------------------------------------------------------------------------

def build_model(views: int = 3, width: int = 24, state_dim: int = 7, n_states: int = 3):
    """The conditioned encoder-decoder (torch is imported here, not at module import).

    Input: the two frames of every view slot and one availability channel per slot (absent
    slots are blank; see ``view_dropout``). Strided 4×4 convolutions 64² → 32² → 16² → 8²
    (``width``, 2·, 4· channels), a FiLM-
    conditioned 3×3 bottleneck, transposed convolutions back up with 1×1-merged skips, and a
    zero-initialised residual head at 64²: ~40 M multiply-adds per sample, so training fits
    the CPU budget.
    """
    import torch
    from torch import nn

    w = width

    class TinyWorldModel(nn.Module):
        def __init__(self):
            super().__init__()
            self.views = views
            act = nn.SiLU
            self.d0 = nn.Sequential(nn.Conv2d(views * 7, w, 4, 2, 1), act())          # 32²
            self.d1 = nn.Sequential(nn.Conv2d(w, 2 * w, 4, 2, 1), act())              # 16²
            self.d2 = nn.Sequential(nn.Conv2d(2 * w, 4 * w, 4, 2, 1), act())          # 8²
            self.mid = nn.Conv2d(4 * w, 4 * w, 3, 1, 1)
            self.cond = nn.Sequential(nn.Linear(n_states * state_dim, 128), act(),
                                      nn.Linear(128, 2 * 4 * w + 2 * 2 * w))
            self.u2 = nn.Sequential(nn.ConvTranspose2d(4 * w, 2 * w, 4, 2, 1), act())  # 16²
            self.m1 = nn.Sequential(nn.Conv2d(4 * w, 2 * w, 1), act())
            self.u1 = nn.Sequential(nn.ConvTranspose2d(2 * w, w, 4, 2, 1), act())      # 32²
            self.m0 = nn.Sequential(nn.Conv2d(2 * w, w, 1), act())
            self.head = nn.ConvTranspose2d(w, views * 3, 4, 2, 1)                     # 64²
            nn.init.zeros_(self.head.weight)   # start as copy-last-frame
            nn.init.zeros_(self.head.bias)
            self.act = act()

        def forward(self, frames, states, available=None):
            # frames: (B, 2, V, 3, S, S) in [−1, 1]; states: (B, 3, 7) in [−1, 1];
            # available: (B, V) 1/0 per view slot (an absent slot's frames are blank).
            b, s_ = frames.shape[0], frames.shape[-1]
            if available is None:
                available = frames.new_ones(b, self.views)
            mask = available.to(frames.dtype)[:, :, None, None].expand(b, self.views, s_, s_)
            x = torch.cat([frames.reshape(b, -1, s_, s_), mask], 1)
            g3, b3, g2, b2 = self.cond(states.reshape(b, -1)).split(
                [4 * w, 4 * w, 2 * w, 2 * w], dim=1)
            h0 = self.d0(x)
            h1 = self.d1(h0)
            h2 = self.d2(h1)
            h = self.act(self.mid(h2) * (1 + g3[:, :, None, None]) + b3[:, :, None, None])
            h = self.u2(h) * (1 + g2[:, :, None, None]) + b2[:, :, None, None]
            h = self.u1(self.m1(torch.cat([h, h1], 1)))
            h = self.m0(torch.cat([h, h0], 1))
            delta = self.head(h).reshape(b, self.views, 3, *frames.shape[-2:])
            return (frames[:, 1] + delta).clamp(-1, 1)

    return TinyWorldModel()


def _to_tensor(frames_uint8: np.ndarray):
    """(…, S, S, 3) uint8 → (…, 3, S, S) float in [−1, 1]."""
    import torch

    t = torch.from_numpy(np.ascontiguousarray(frames_uint8)).float()
    return t.movedim(-1, -3) / 127.5 - 1.0


def _to_uint8(x) -> np.ndarray:
    return ((x.detach().movedim(-3, -1).clamp(-1, 1) + 1) * 127.5).round().byte().cpu().numpy()


def psnr(a: np.ndarray, b: np.ndarray) -> float:
    """Peak signal-to-noise ratio of uint8 images, dB."""
    mse = float(np.mean((a.astype(np.float64) - b.astype(np.float64)) ** 2))
    return float("inf") if mse == 0 else 10.0 * math.log10(255.0 ** 2 / mse)


# -- training and evaluation ----------------------------------------------------------------------

class TinyTrainConfig(BaseModel):
    """Training of the tiny world model (the defaults took 13 min on 1 shared CPU core)."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    views: tuple[str, ...] | None = Field(
        None, description="camera names in slot order; None: each episode's third-person "
                          "cameras in file order, then the wrist")
    wrist: tuple[str, ...] = ("robot0_eye_in_hand",)
    width: int = Field(24, ge=4)
    steps: int = Field(3000, gt=0, description="optimizer steps: the only bound on training")
    batch_size: int = Field(32, gt=0)
    lr: float = Field(2e-3, gt=0)
    motion_weight: float = Field(10.0, ge=0, description="extra L1 weight per unit of change")
    wrist_weight: float = Field(0.5, ge=0, description="L1 weight of the wrist view")
    view_dropout: float = Field(0.25, ge=0, lt=1, description="P(a view slot is absent)")
    weight_decay: float = Field(1e-4, ge=0)
    seed: int = 0
    threads: int = Field(2, ge=1)
    stride: int = Field(2, ge=1, description="sample every stride-th step of a demo")
    held_out: float = Field(0.1, ge=0.0, lt=1.0, description="fraction of episodes held out")
    control_hz: float = 20.0


def split_episodes(groups: Sequence[str], held_out: float, seed: int
                   ) -> tuple[list[int], list[int]]:
    """Deterministic episode-level (train, held-out) split, stratified by group (task)."""
    rng = np.random.default_rng(seed)
    train_idx, held = [], []
    for g in sorted(set(groups)):
        members = [i for i, x in enumerate(groups) if x == g]
        order = rng.permutation(members).tolist()
        k = int(round(held_out * len(order))) if len(order) > 1 else 0
        k = max(1, k) if held_out > 0 and len(order) > 1 else k
        held += order[:k]
        train_idx += order[k:]
    return sorted(train_idx), sorted(held)


def train(episodes: Sequence[Episode], cfg: TinyTrainConfig, out: str | Path,
          layout: StateLayout = StateLayout(), groups: Sequence[str] | None = None,
          log=print) -> dict[str, Any]:
    """Train on the training split, evaluate on the held-out split, save the checkpoint.

    Args:
        groups: a label per episode (its task) to stratify the held-out split by.
    """
    import torch
    from mail_reference.model import weights_digest   # one weights digest for every checkpoint

    torch.manual_seed(cfg.seed)
    torch.set_num_threads(cfg.threads)
    torch.use_deterministic_algorithms(True)   # same command, same weights (bit for bit)
    groups = list(groups) if groups is not None else ["all"] * len(episodes)
    tr_idx, ho_idx = split_episodes(groups, cfg.held_out, cfg.seed)
    data = make_samples([episodes[i] for i in tr_idx], cfg.views, layout, stride=cfg.stride,
                        wrist=cfg.wrist)
    n_views = data.frames[0].shape[1]
    # The model's stored percentile statistics: the OOD box and the normalisation.
    flat = data.states.reshape(-1, data.states.shape[-1])
    low, high = np.percentile(flat, 1, axis=0), np.percentile(flat, 99, axis=0)
    high = np.maximum(high, low + 1e-3)   # a constant dimension still gets a valid box
    sn = normalize_bound(data.states, low, high).astype(np.float32)
    model = build_model(n_views, cfg.width)
    opt = torch.optim.AdamW(model.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    rng = np.random.default_rng(cfg.seed)
    views0 = list(cfg.views) if cfg.views is not None else episode_views(episodes[tr_idx[0]],
                                                                          cfg.wrist)
    view_w = torch.tensor([cfg.wrist_weight if v in cfg.wrist else 1.0 for v in views0]
                          ).reshape(1, -1, 1, 1, 1)
    t0 = time.perf_counter()
    log(f"tiny world model: {len(tr_idx)} train / {len(ho_idx)} held-out episodes, "
        f"{len(data)} samples, {sum(p.numel() for p in model.parameters()) / 1e6:.2f} M params")
    model.train()
    losses = []
    for step in range(cfg.steps):
        rows = rng.integers(0, len(data), cfg.batch_size)
        x, _, y = data.batch(rows)
        # View dropout: the policy may use only some cameras (the benchmark renders only
        # those), so slots go absent at random, never all of them; absent slots are blank.
        avail = rng.random((len(rows), n_views)) >= cfg.view_dropout
        avail[~avail.any(1), 0] = True
        x[np.repeat(~avail[:, None, :], 2, axis=1)] = 0   # (B, 2, V) mask: both times
        y[~avail] = 0
        for g in opt.param_groups:   # cosine decay over the steps
            g["lr"] = cfg.lr * 0.5 * (1 + math.cos(math.pi * step / cfg.steps))
        cur, target = _to_tensor(x[:, 1]), _to_tensor(y)
        av = torch.from_numpy(avail.astype(np.float32))
        pred = model(_to_tensor(x), torch.from_numpy(sn[rows]), av)
        # Weighted L1: pixels that change count more (the moving arm is a small part of a
        # third-person view), and the served third-person views more than the wrist, whose
        # prediction only feeds the consistency check.
        change = (target - cur).abs().mean(dim=2, keepdim=True)
        weight = (1.0 + cfg.motion_weight * change) * view_w * av[:, :, None, None, None]
        loss = ((pred - target).abs() * weight).sum() / weight.expand_as(pred).sum()
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(loss.item())
        if (step + 1) % 200 == 0:
            log(f"  step {step + 1:6d}  L1 {np.mean(losses[-200:]):.4f}  "
                f"{time.perf_counter() - t0:6.0f} s")
    seconds = time.perf_counter() - t0
    views = views0
    wrist_slots = [i for i, v in enumerate(views) if v in cfg.wrist]
    ckpt = {"state_dict": model.state_dict(), "views": views, "wrist_slots": wrist_slots,
            "width": cfg.width, "size": SIZE, "interval": INTERVAL,
            "control_hz": cfg.control_hz, "state_01": low.tolist(), "state_99": high.tolist(),
            "layout": layout.__dict__, "train": cfg.model_dump(), "steps": cfg.steps,
            "seconds": seconds, "train_episodes": tr_idx, "held_out_episodes": ho_idx,
            "data_digest": data.digest(), "weights_digest": weights_digest(model),
            "final_l1": float(np.mean(losses[-200:]))}
    ckpt["metrics"] = evaluate_patterns(
        model, [episodes[i] for i in ho_idx], cfg.views, low, high, layout,
        cfg.wrist) if ho_idx else {}
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    torch.save(ckpt, out)
    log(f"saved {out} ({out.stat().st_size / 1e6:.2f} MB) after {cfg.steps} steps, {seconds:.0f} s; "
        f"held-out: {ckpt['metrics']}")
    return ckpt


def evaluate_model(model, episodes: Sequence[Episode], views: Sequence[str] | None, low, high,
                   layout: StateLayout = StateLayout(), rollout_blocks: int = 8,
                   wrist: Sequence[str] = ("robot0_eye_in_hand",),
                   available: Sequence[bool] | None = None) -> dict:
    """Held-out PSNR (dB) of one-interval predictions and of 8-block rollouts vs copy-last.

    One-step: from real frames at t − 8 and t, every 8 steps. Rollout (the route's regime
    under third-person loss): from a real start at a third of the episode, up to 8 blocks (64
    steps, the generation cap; fewer where the episode ends), third-person views fed back
    from the model's own predictions, the wrist from the real frames; scored on the
    third-person views against the frozen last real frame (copy-last baseline).

    Args:
        available: which view slots the policy has (default all); absent ones are blanked
            and not scored.
    """
    import torch

    if not episodes:
        return {}
    data = make_samples(episodes, views, layout, stride=INTERVAL, wrist=wrist)
    n_views = data.frames[0].shape[1]
    avail = np.ones(n_views, bool) if available is None else np.asarray(available, bool)
    av = torch.from_numpy(avail.astype(np.float32))[None]
    names = list(views) if views is not None else episode_views(episodes[0], wrist)
    wslots = [i for i, n in enumerate(names) if n in wrist and avail[i]]
    tslots = [i for i, n in enumerate(names) if n not in wrist and avail[i]]
    model.eval()
    pred_psnr, copy_psnr = [], []
    with torch.no_grad():
        for i in range(0, len(data), 64):
            rows = np.arange(i, min(i + 64, len(data)))
            x, st, y = data.batch(rows)
            x[:, :, ~avail] = 0
            sn = torch.from_numpy(normalize_bound(st, low, high).astype(np.float32))
            p = _to_uint8(model(_to_tensor(x), sn, av.expand(len(rows), -1)))
            pred_psnr += [[psnr(p[j, v], y[j, v]) for v in range(n_views)]
                          for j in range(len(y))]
            copy_psnr += [[psnr(x[j, 1, v], y[j, v]) for v in range(n_views)]
                          for j in range(len(y))]
    pred_psnr, copy_psnr = np.asarray(pred_psnr), np.asarray(copy_psnr)
    used = wslots + tslots
    out = {"views": [n if a else None for n, a in zip(names, avail)],
           "samples": int(len(data)),
           "one_step_psnr": float(pred_psnr[:, used].mean()),
           "one_step_copy_psnr": float(copy_psnr[:, used].mean()),
           "one_step_psnr_third_person": float(pred_psnr[:, tslots].mean()),
           "one_step_copy_psnr_third_person": float(copy_psnr[:, tslots].mean())}
    if wslots:
        out["one_step_psnr_wrist"] = float(pred_psnr[:, wslots].mean())
        out["one_step_copy_psnr_wrist"] = float(copy_psnr[:, wslots].mean())
    roll, copy, gen_s = [], [], []
    for e_i, ep in enumerate(episodes):
        small = data.frames[e_i].copy()
        small[:, ~avail] = 0
        poses = [layout.pose(p) for p in ep.proprio]
        start = max(INTERVAL, ep.length // 3)
        blocks = min(rollout_blocks, (ep.length - 1 - start) // INTERVAL)
        if blocks < 1:
            continue
        prev, cur = small[start - INTERVAL].copy(), small[start].copy()
        for b in range(blocks):
            t = start + b * INTERVAL
            nxt = integrate_deltas(poses[t], ep.actions[t:t + INTERVAL],
                                   position_scale=layout.position_scale,
                                   rotation_scale=layout.rotation_scale)[-1]
            st = np.stack([poses[t - INTERVAL].vector(), poses[t].vector(), nxt.vector()])
            stn = torch.from_numpy(normalize_bound(st, low, high).astype(np.float32))[None]
            t_gen = time.perf_counter()
            with torch.no_grad():
                p = _to_uint8(model(_to_tensor(np.stack([prev, cur])[None]), stn, av))[0]
            gen_s.append(time.perf_counter() - t_gen)
            truth = small[t + INTERVAL]
            roll.append(np.mean([psnr(p[v], truth[v]) for v in tslots]))
            copy.append(np.mean([psnr(small[start][v], truth[v]) for v in tslots]))
            p[wslots] = truth[wslots]   # the surviving wrist enters the memory as observed
            p[~avail] = 0
            prev, cur = cur, p
    if roll:
        out["rollout_psnr_third_person"] = float(np.mean(roll))
        out["rollout_copy_psnr_third_person"] = float(np.mean(copy))
        out["rollout_blocks"] = len(roll)
        out["ms_per_block"] = 1e3 * float(np.median(gen_s))   # one generation, this CPU
    return out


def evaluate_patterns(model, episodes: Sequence[Episode], views: Sequence[str] | None, low,
                      high, layout: StateLayout, wrist: Sequence[str]) -> dict:
    """Held-out metrics with every view, and with only the first third-person camera and the
    wrist (a policy like the reference VLA, which uses agentview and the wrist)."""
    out = {"all_views": evaluate_model(model, episodes, views, low, high, layout, wrist=wrist)}
    names = list(views) if views is not None else episode_views(episodes[0], wrist)
    tp = [i for i, n in enumerate(names) if n not in wrist]
    if len(tp) > 1:
        subset = [n in wrist or i == tp[0] for i, n in enumerate(names)]
        out["first_third_person_and_wrist"] = evaluate_model(
            model, episodes, views, low, high, layout, wrist=wrist, available=subset)
    return out


def load_checkpoint(path: str | Path, device: str = "cpu"):
    """(model, checkpoint dict) from a file written by :func:`train`."""
    import torch

    ckpt = torch.load(path, map_location=device, weights_only=False)
    model = build_model(len(ckpt["views"]), ckpt["width"])
    model.load_state_dict(ckpt["state_dict"])
    return model.to(device).eval(), ckpt


def evaluate(episodes: Sequence[Episode], checkpoint: str | Path) -> dict:
    """Held-out metrics of a saved checkpoint on ``episodes``."""
    model, ckpt = load_checkpoint(checkpoint)
    cfg = ckpt["train"]
    views = tuple(cfg["views"]) if cfg.get("views") else None
    return evaluate_patterns(model, episodes, views, np.asarray(ckpt["state_01"]),
                             np.asarray(ckpt["state_99"]), StateLayout(**ckpt["layout"]),
                             tuple(cfg["wrist"]))


# -- the backend ----------------------------------------------------------------------------------

class TinyWorldModelBackend:
    """The tiny world model behind the adapter's ``generate`` (one history frame, 2-frame block).

    The block is [current, prediction one interval ahead] at ``control_hz / 8`` frames per
    second, so the adapter serves the prediction at each query. Use it with
    ``history_idx=(-2,)`` (the ``tiny-world-model`` predictor does).
    """

    class Config(BaseModel):
        model_config = ConfigDict(frozen=True, extra="forbid")

        checkpoint: str | None = Field(None, description="default: the shipped checkpoint")
        device: str = "cpu"
        threads: int | None = Field(None, ge=1, description="torch threads (None: leave)")

    def __init__(self, config: "TinyWorldModelBackend.Config | None" = None) -> None:
        c = self.config = config if config is not None else self.Config()
        path = Path(c.checkpoint) if c.checkpoint else SHIPPED_CHECKPOINT
        if not path.is_file():
            raise BackendUnavailable(
                f"tiny world model: no checkpoint at {str(path)!r}; train one with "
                "`mail world-model train --demos DEMOS.hdf5 --out PATH` and pass "
                "backend_config.checkpoint")
        import torch

        if c.threads is not None:
            torch.set_num_threads(c.threads)
        self._torch = torch
        # one copy of the weights per process (eval only): a GPU host shares it between
        # the instances it makes per rollout worker (mail_sdk.plugins.shared)
        self.model, ckpt = shared(file_key(path, c.device, "tiny-world-model"),
                                  lambda: load_checkpoint(path, c.device))
        self.views = tuple(ckpt["views"])
        wrist = set(ckpt.get("wrist_slots", []))
        roles = tuple(Role.WRIST if i in wrist else Role.THIRD_PERSON
                      for i in range(len(self.views)))
        # Trained with view dropout: a slot the policy has no camera for may stay absent.
        self.spec = BackendSpec(
            name="tiny", height=ckpt["size"], width=ckpt["size"], num_views=len(self.views),
            num_history=1, num_frames=2, frame_hz=ckpt["control_hz"] / ckpt["interval"],
            state_low=tuple(ckpt["state_01"]), state_high=tuple(ckpt["state_99"]),
            view_roles=roles, absent_views=ckpt["train"].get("view_dropout", 0) > 0)
        self.metrics = ckpt.get("metrics", {})

    def generate(self, current: np.ndarray, history: np.ndarray, action_cond: np.ndarray,
                 text: str | None, available: np.ndarray | None = None) -> np.ndarray:
        s = self.spec
        if history.shape != (1, *current.shape) or action_cond.shape != (3, s.state_dim):
            raise ValueError(f"tiny world model: expected history {(1, *current.shape)} and "
                             f"action_cond (3, {s.state_dim}); got {history.shape}, "
                             f"{action_cond.shape} (set history_idx=(-2,))")
        frames = _to_tensor(np.stack([history[0], current])[None]).to(self.config.device)
        states = self._torch.from_numpy(np.asarray(action_cond, np.float32))[None]
        avail = np.ones(len(current), bool) if available is None else np.asarray(available, bool)
        av = self._torch.from_numpy(avail.astype(np.float32))[None].to(self.config.device)
        with self._torch.no_grad():
            nxt = _to_uint8(self.model(frames, states.to(self.config.device), av))[0]
        nxt[~avail] = 0
        return np.stack([current, nxt])


# -- command line ---------------------------------------------------------------------------------

def from_demos(paths: str | Path | Sequence[str | Path], tasks: Sequence[str] | None = None
               ) -> tuple[list[Episode], list[str]]:
    """Episodes and their tasks from reference demonstrations (``mail_reference.demos``), in
    file order."""
    from mail_reference.demos import load_files

    demos = load_files([paths] if isinstance(paths, (str, Path)) else list(paths), tasks)
    return ([Episode(images=dict(d.images), proprio=np.asarray(d.proprio),
                     actions=np.asarray(d.actions)) for d in demos], [d.task for d in demos])
