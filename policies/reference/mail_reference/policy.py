"""The ``reference`` Policy plugin: the reference VLA in-process on torch (CPU by default)."""

from __future__ import annotations

import json
from typing import Any, Sequence

import numpy as np
import torch
from pydantic import Field

from mail_sdk.plugins import file_key, shared
from mail_sdk.protocols import PolicySpec
from mail_sdk.types import ActionChunk, CameraSpec, FrozenModel, Observation

from . import resolve_checkpoint
from .config import ModelConfig
from .model import ReferenceVLA, weights_digest
from .preprocess import downsample, instruction_tokens

MAX_WORDS = 16


class Normalizer(FrozenModel):
    """Proprio and action standardisation fitted on the training data (stored in checkpoints).

    An action dimension that is constant in the data (``action_scale`` 0) is output as its
    constant: it carries no information, and an L1 loss on it would only inject sign noise
    into the shared layers.
    """

    mean: tuple[float, ...]
    std: tuple[float, ...]
    action_mean: tuple[float, ...] = ()
    action_scale: tuple[float, ...] = ()

    def apply(self, x: np.ndarray) -> np.ndarray:
        return (np.asarray(x, np.float32) - np.asarray(self.mean, np.float32)) / \
            np.asarray(self.std, np.float32)

    def actions(self, out: np.ndarray) -> np.ndarray:
        """Network output (normalised) → actions."""
        if not self.action_mean:
            return np.asarray(out, np.float64)
        return np.asarray(self.action_mean) + np.asarray(self.action_scale) * np.asarray(out, np.float64)

    @classmethod
    def fit(cls, proprio: np.ndarray, actions: np.ndarray, eps: float = 1e-4) -> "Normalizer":
        a_std = actions.std(0)
        return cls(mean=tuple(map(float, proprio.mean(0))),
                   std=tuple(map(float, np.maximum(proprio.std(0), 1e-3))),
                   action_mean=tuple(map(float, actions.mean(0))),
                   action_scale=tuple(float(s) if s > eps else 0.0 for s in a_std))


def load_checkpoint(path: str, device: str = "cpu") -> tuple[ReferenceVLA, Normalizer, dict]:
    """Load a checkpoint written by ``mail train`` → (model in eval mode, normaliser, meta)."""
    p = resolve_checkpoint(path)
    blob = torch.load(p, map_location=device, weights_only=False)
    try:
        cfg = ModelConfig.model_validate(blob["model_config"])
        model = ReferenceVLA(cfg).to(device)
        model.load_state_dict(blob["state_dict"])
        norm = Normalizer.model_validate(blob["normalizer"])
    except (KeyError, RuntimeError, ValueError) as e:
        raise ValueError(f"reference checkpoint {p}: not a checkpoint written by `mail train` "
                         f"({type(e).__name__}: {e})") from e
    model.eval()
    return model, norm, blob.get("meta", {})


def batch_inputs(images: np.ndarray, avail: np.ndarray, proprio: np.ndarray,
                 words: np.ndarray, device: str = "cpu") -> tuple[torch.Tensor, ...]:
    """numpy (B, C, S, S, 3) uint8 etc. → model tensors; masked slots become zero placeholders."""
    av = np.asarray(avail, dtype=bool)
    img = np.where(av[:, :, None, None, None], images, 0)  # App. B: inert zero placeholder
    x = torch.from_numpy(np.ascontiguousarray(img)).to(device)
    x = x.permute(0, 1, 4, 2, 3).float().div_(255.0)
    return (x, torch.from_numpy(av.astype(np.float32)).to(device),
            torch.from_numpy(np.asarray(proprio, np.float32)).to(device),
            torch.from_numpy(np.asarray(words, np.int64)).to(device))


class ReferencePolicy:
    """The reference VLA as a MAIL-Bench Policy (in-process torch).

    The chunk head is deterministic (L1 regression), so ``reset(seed)`` only records the seed:
    the paired healthy and fault rollouts get identical actions for identical inputs.
    """


    class Config(FrozenModel):
        checkpoint: str | None = Field(
            None, description="shipped name (base, clean-ft, mvft) or path; None = random init")
        device: str = "cpu"
        threads: int | None = Field(1, ge=1, description="torch CPU threads (None: leave as is)")
        camera_size: int = Field(128, gt=0, description="declared camera side; downsampled inside")
        seed: int = Field(0, description="init seed when no checkpoint is given")
        model: dict[str, Any] = Field(default_factory=dict,
                                      description="ModelConfig overrides when checkpoint is None")

    def __init__(self, config: "ReferencePolicy.Config | None" = None, **kwargs: Any):
        cfg = config or self.Config(**kwargs)
        self.config = cfg
        if cfg.threads is not None:
            torch.set_num_threads(cfg.threads)
        if cfg.checkpoint is not None:
            path = resolve_checkpoint(cfg.checkpoint)  # weights shared in-process (eval only)
            self.model, self.normalizer, self.meta = shared(
                file_key(path, cfg.device, "reference"),
                lambda: load_checkpoint(str(path), cfg.device))
        else:
            torch.manual_seed(cfg.seed)
            mc = ModelConfig.model_validate(cfg.model)
            self.model = ReferenceVLA(mc).to(cfg.device).eval()
            self.normalizer = Normalizer(mean=(0.0,) * mc.proprio_dim, std=(1.0,) * mc.proprio_dim)
            self.meta = {}
        mc = self.model.cfg
        if cfg.camera_size % mc.image_size:
            raise ValueError(f"reference policy: camera_size {cfg.camera_size} must be a multiple "
                             f"of the encoder's image_size {mc.image_size}")
        self.spec = PolicySpec(
            cameras=tuple(CameraSpec(name=c.name, role=c.role, height=cfg.camera_size,
                                     width=cfg.camera_size) for c in mc.cameras),
            action_dim=mc.action_dim, horizon=mc.horizon, proprio_dim=mc.proprio_dim,
            supports_masks=True, weights=weights_digest(self.model))
        self._words = instruction_tokens("", mc.vocab, MAX_WORDS)
        self._seed = 0

    def reset(self, seed: int, instruction: str) -> None:
        self._seed = int(seed)
        self._words = instruction_tokens(instruction, self.model.cfg.vocab, MAX_WORDS)

    # Forkable: the chunk head is deterministic and keeps no history, so the episode's seed
    # and instruction tokens are its whole state.
    def snapshot(self) -> bytes:
        return json.dumps({"seed": self._seed, "words": self._words.tolist()}).encode()

    def restore(self, snapshot: bytes) -> None:
        try:
            d = json.loads(snapshot)
            seed, words = int(d["seed"]), np.asarray(d["words"], np.int64)
        except (ValueError, KeyError, TypeError) as e:
            raise ValueError(f"reference policy: not a snapshot of this policy "
                             f"({type(e).__name__}: {e})") from None
        if words.shape != self._words.shape:
            raise ValueError(f"reference policy: snapshot holds {words.shape[0]} instruction "
                             f"tokens, this policy uses {self._words.shape[0]}")
        self._seed, self._words = seed, words

    def act(self, observation: Observation) -> ActionChunk:
        return self.act_batch([(self, observation)])[0]

    def act_batch(self, queries: Sequence[tuple["ReferencePolicy", Observation]]
                  ) -> list[ActionChunk]:
        """``mail_sdk.Batched``: one forward pass for the queries of several rollouts, each
        ``(its policy instance, its observation)``; the model runs per sample (``per_sample``
        of :meth:`ReferenceVLA.forward`), so each chunk equals the instance's own ``act``
        bit for bit, whatever else is in the batch."""
        mc = self.model.cfg
        s = mc.image_size
        n = len(queries)
        images = np.zeros((n, len(mc.cameras), s, s, 3), np.uint8)
        avail = np.zeros((n, len(mc.cameras)), bool)
        proprio = np.zeros((n, mc.proprio_dim), np.float32)
        words = np.zeros((n, MAX_WORDS), np.int64)
        for j, (policy, observation) in enumerate(queries):
            if policy.spec != self.spec:
                raise ValueError(f"reference policy: batch item {j} is a policy with other "
                                 f"weights or cameras ({policy.spec.weights} vs "
                                 f"{self.spec.weights}); batch only instances of one checkpoint")
            for i, cam in enumerate(self.spec.cameras):
                frame = observation.frames.get(cam.name)
                if frame is None:
                    raise ValueError(f"reference policy: observation at query "
                                     f"{observation.query} has no frame for declared camera "
                                     f"{cam.name!r} (got {sorted(observation.frames)}); pass "
                                     "Frame.missing for a lost one")
                if frame.pixels is not None:
                    cam.check_pixels(frame.pixels, f"query {observation.query}")
                    images[j, i] = downsample(frame.pixels, s)
                    avail[j, i] = True
            if observation.proprio.shape != (mc.proprio_dim,):
                raise ValueError(f"reference policy: proprio has shape "
                                 f"{observation.proprio.shape}, the checkpoint expects "
                                 f"({mc.proprio_dim},)")
            proprio[j] = policy.normalizer.apply(observation.proprio)
            words[j] = policy._words
        with torch.inference_mode():
            out = self.model(*batch_inputs(images, avail, proprio, words, self.config.device),
                             per_sample=True)
        actions = np.clip(self.normalizer.actions(out.double().cpu().numpy()), -1.0, 1.0)
        return [ActionChunk(actions=actions[j], metadata={"available": avail[j].tolist()})
                for j in range(n)]
