"""Training the reference VLA: base on clean data, then the paper's matched fine-tunes.

Stages (paper §5 "Ablation Setup"):
    base      from scratch, all cameras available.
    clean-ft  from base, the same data, the same data order and the same number of extra
              steps, all cameras available.
    mvft      identical to clean-ft except that each sample's availability comes from the
              curriculum C (eq. 4, Table 5); missing cameras get the zero placeholder and
              are masked (eq. 11).

Everything random — initialisation, data order, random-shift augmentation, curriculum — is a
function of the recorded seeds; with ``torch.use_deterministic_algorithms`` and a fixed thread
count the same command gives bit-identical weights.
"""

from __future__ import annotations

import hashlib
import json
import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Literal

import numpy as np
import torch
from pydantic import Field

from mail_sdk.curriculum import HEALTHY_ONLY, AvailabilityCurriculum, CurriculumConfig
from mail_sdk.types import FrozenModel

from .config import ModelConfig
from .model import ReferenceVLA, n_parameters, weights_digest
from .policy import MAX_WORDS, Normalizer, batch_inputs, load_checkpoint
from .preprocess import instruction_tokens

Stage = Literal["base", "clean-ft", "mvft"]


class TrainConfig(FrozenModel):
    """One training stage. FT stages must differ only in ``stage`` (and so the curriculum)."""

    stage: Stage = "base"
    steps: int = Field(3000, gt=0)
    batch_size: int = Field(64, gt=0)
    lr: float = Field(3e-4, gt=0)
    weight_decay: float = Field(1e-4, ge=0)
    warmup: int = Field(100, ge=0)
    seed: int = 0
    threads: int = Field(2, ge=1)
    shift: int = Field(4, ge=0, description="random-shift augmentation, ± pixels")
    curriculum: CurriculumConfig = Field(default_factory=CurriculumConfig,
                                         description="C for the mvft stage (Table 5 defaults)")
    curriculum_seed: int = 0
    init: str | None = Field(None, description="checkpoint to fine-tune from (required for FT)")
    model: dict[str, Any] = Field(default_factory=dict, description="ModelConfig overrides (base)")
    log_every: int = Field(100, gt=0)


@dataclass
class TrainData:
    """Demonstration frames in memory, flattened over episodes.

    Attributes:
        images: (N, C, S, S, 3) uint8, cameras in ``camera_names`` order.
        proprio: (N, P) float32.
        actions: (N, A) float32, the action executed at each frame.
        episode: (N,) int episode index; ``frame``: (N,) index within the episode.
        lengths: (E,) episode lengths; ``starts``: (E,) offsets of each episode's first frame.
        words: (E, MAX_WORDS) hashed instruction of each episode.
        camera_names, camera_roles: the cameras (roles as "wrist" / "third_person").
        digest: sha256 of the arrays (recorded with the checkpoint).
    """

    images: np.ndarray
    proprio: np.ndarray
    actions: np.ndarray
    episode: np.ndarray
    frame: np.ndarray
    lengths: np.ndarray
    starts: np.ndarray
    words: np.ndarray
    camera_names: tuple[str, ...]
    camera_roles: tuple[str, ...]
    digest: str = ""

    def __post_init__(self):
        if not self.digest:
            h = hashlib.sha256()
            for a in (self.images, self.proprio, self.actions, self.episode, self.words):
                h.update(np.ascontiguousarray(a).tobytes())
            h.update(json.dumps([self.camera_names, self.camera_roles]).encode())
            self.digest = h.hexdigest()

    @classmethod
    def from_episodes(cls, episodes: list[dict], camera_names, camera_roles, vocab: int = 512):
        """Build from dicts with ``images`` (T, C, S, S, 3), ``proprio``, ``actions``, ``instruction``."""
        if not episodes:
            raise ValueError("TrainData: no episodes (record demonstrations first: `mail record-demos`)")
        lengths = np.array([len(e["actions"]) for e in episodes])
        starts = np.r_[0, np.cumsum(lengths)[:-1]]
        return cls(
            images=np.concatenate([e["images"] for e in episodes]),
            proprio=np.concatenate([e["proprio"] for e in episodes]).astype(np.float32),
            actions=np.concatenate([e["actions"] for e in episodes]).astype(np.float32),
            episode=np.repeat(np.arange(len(episodes)), lengths),
            frame=np.concatenate([np.arange(n) for n in lengths]),
            lengths=lengths, starts=starts,
            words=np.stack([instruction_tokens(e["instruction"], vocab, MAX_WORDS) for e in episodes]),
            camera_names=tuple(camera_names), camera_roles=tuple(camera_roles))

    def chunk_index(self, horizon: int) -> np.ndarray:
        """(N, h) indices of the next h actions, padded with the episode's last action."""
        e = self.episode
        idx = self.starts[e][:, None] + self.frame[:, None] + np.arange(horizon)[None]
        last = (self.starts[e] + self.lengths[e] - 1)[:, None]
        return np.minimum(idx, last)


def set_determinism(seed: int, threads: int) -> None:
    torch.manual_seed(seed)
    torch.set_num_threads(threads)
    torch.use_deterministic_algorithms(True)


def _random_shift(images: np.ndarray, pad: int, rng: np.random.Generator) -> np.ndarray:
    """Per image, pad by edge replication and crop back at a random offset (±pad px)."""
    if pad == 0:
        return images
    b, c, s = images.shape[:3]
    padded = np.pad(images, ((0, 0), (0, 0), (pad, pad), (pad, pad), (0, 0)), mode="edge")
    dy, dx = rng.integers(0, 2 * pad + 1, size=(2, b, c))
    rows = dy[..., None] + np.arange(s)  # (b, c, s)
    cols = dx[..., None] + np.arange(s)
    bi, ci = np.arange(b)[:, None, None, None], np.arange(c)[None, :, None, None]
    return padded[bi, ci, rows[..., :, None], cols[..., None, :]]


def train(data: TrainData, cfg: TrainConfig, out: str | Path | None = None,
          log: Callable[[str], None] = print) -> dict:
    """Run one stage; write ``out`` (.pt) and ``out`` with .json beside it when given.

    Returns:
        The metadata recorded beside the checkpoint (seeds, data digest, losses, wall time).
    """
    t0 = time.time()
    set_determinism(cfg.seed, cfg.threads)
    if cfg.stage == "base":
        if cfg.init is not None:
            raise ValueError("stage 'base' trains from scratch; drop --init")
        roles = [{"name": n, "role": r} for n, r in zip(data.camera_names, data.camera_roles)]
        mcfg = ModelConfig.model_validate({"cameras": roles, "image_size": data.images.shape[2],
                                           "proprio_dim": data.proprio.shape[1],
                                           "action_dim": data.actions.shape[1], **cfg.model})
        model = ReferenceVLA(mcfg)
        normalizer = Normalizer.fit(data.proprio, data.actions)
        init_digest = None
    else:
        if cfg.init is None:
            raise ValueError(f"stage {cfg.stage!r} fine-tunes a base checkpoint: pass --init")
        model, normalizer, _ = load_checkpoint(cfg.init)
        model.train()
        mcfg = model.cfg
        if mcfg.camera_names != data.camera_names:
            raise ValueError(f"--init {cfg.init}: checkpoint cameras {mcfg.camera_names} differ "
                             f"from the data's {data.camera_names}")
        init_digest = weights_digest(model)
    model.train()
    curriculum = AvailabilityCurriculum(cfg.curriculum if cfg.stage == "mvft" else HEALTHY_ONLY,
                                        seed=cfg.curriculum_seed)
    cam_roles = [0 if r == "wrist" else 1 for r in data.camera_roles]
    opt = torch.optim.AdamW(model.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)

    def lr_at(step: int) -> float:  # linear warm-up, cosine decay to 0
        if step < cfg.warmup:
            return cfg.lr * (step + 1) / cfg.warmup
        p = (step - cfg.warmup) / max(1, cfg.steps - cfg.warmup)
        return cfg.lr * 0.5 * (1 + math.cos(math.pi * p))

    chunks = data.chunk_index(mcfg.horizon)
    prop_n = normalizer.apply(data.proprio)
    a_mean = np.asarray(normalizer.action_mean, np.float32)
    a_scale = np.asarray(normalizer.action_scale, np.float32)
    informative = torch.from_numpy(a_scale > 0)
    act_n = (data.actions - a_mean) / np.where(a_scale > 0, a_scale, 1.0)
    n = len(data.actions)
    losses, masked_frac, order, pos, epoch = [], [], None, n, -1
    for step in range(cfg.steps):
        if pos + cfg.batch_size > n:  # a new epoch: a fresh permutation from (seed, epoch)
            epoch += 1
            order, pos = np.random.default_rng([cfg.seed, epoch]).permutation(n), 0
        idx = np.sort(order[pos:pos + cfg.batch_size])
        pos += cfg.batch_size
        rng = np.random.default_rng([cfg.seed, 1_000_003, step])
        images = _random_shift(data.images[idx], cfg.shift, rng)
        roles = curriculum.frame_masks(data.episode[idx], data.frame[idx], data.lengths[data.episode[idx]], epoch)
        avail = roles[:, cam_roles]  # third-person cameras share their role's state
        x, m, p, w = batch_inputs(images, avail, prop_n[idx], data.words[data.episode[idx]])
        target = torch.from_numpy(act_n[chunks[idx]])
        for g in opt.param_groups:
            g["lr"] = lr_at(step)
        pred = model(x, m, p, w)
        # L1 on the (normalised) chunk, over the dimensions that vary in the data.
        loss = torch.nn.functional.l1_loss(pred[..., informative], target[..., informative])
        opt.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(model.parameters(), 1.0)
        opt.step()
        losses.append(float(loss.detach()))
        masked_frac.append(float(1 - avail.mean()))
        if (step + 1) % cfg.log_every == 0 or step + 1 == cfg.steps:
            k = min(cfg.log_every, len(losses))
            log(f"[{cfg.stage}] step {step + 1}/{cfg.steps}  L1 {np.mean(losses[-k:]):.4f}  "
                f"masked {np.mean(masked_frac[-k:]):.3f}  lr {lr_at(step):.2e}  "
                f"{time.time() - t0:.0f}s")
    model.eval()
    meta = {
        "stage": cfg.stage, "train_config": json.loads(cfg.model_dump_json()),
        "model_config": json.loads(mcfg.model_dump_json()), "parameters": n_parameters(model),
        "data_digest": data.digest, "n_frames": int(n), "n_episodes": int(len(data.lengths)),
        "epochs": epoch + 1, "init_weights_digest": init_digest,
        "weights_digest": weights_digest(model), "final_l1": float(np.mean(losses[-cfg.log_every:])),
        "l1_curve": [float(np.mean(losses[i:i + cfg.log_every]))
                     for i in range(0, len(losses), cfg.log_every)],
        "masked_fraction": float(np.mean(masked_frac)), "wall_s": round(time.time() - t0, 1),
        "torch": torch.__version__, "threads": cfg.threads,
    }
    if out is not None:
        save_checkpoint(model, normalizer, meta, out)
    return meta


def save_checkpoint(model: ReferenceVLA, normalizer: Normalizer, meta: dict, out: str | Path) -> Path:
    """Write ``out`` (.pt) and the JSON record beside it (``out`` with suffix .json)."""
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    torch.save({"model_config": json.loads(model.cfg.model_dump_json()),
                "state_dict": model.state_dict(), "normalizer": normalizer.model_dump(),
                "meta": meta}, out)
    rec = dict(meta, checkpoint=out.name, checkpoint_sha256=hashlib.sha256(out.read_bytes()).hexdigest())
    out.with_suffix(".json").write_text(json.dumps(rec, indent=2) + "\n")
    return out
