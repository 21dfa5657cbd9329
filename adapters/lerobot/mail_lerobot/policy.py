"""A LeRobot ``PreTrainedPolicy`` as a MAIL Policy (registered policy ``lerobot``).

What a query does, in lerobot's own terms:

1. **Batch.** Each declared camera goes to its ``observation.images.<key>`` feature (uint8
   H×W×3 → float (1, 3, H, W) in [0, 1], lerobot's ``prepare_observation_for_inference``),
   the chosen proprio entries to ``observation.state``, the instruction to ``task``; then the
   policy's preprocessor pipeline (normalisation, tokenizer, device).
2. **Chunk.** The policy's action queue is flushed and ``select_action`` is called once: it
   computes a fresh chunk of ``n_action_steps`` actions, returns the first and queues the
   rest, which are drained at once. So every ``act`` is a fresh chunk — in particular the
   query at the fault onset T_f, where the engine discards the rest of the current chunk
   (§3.2) — while the policy's other state (Diffusion's observation history, ACT's temporal
   ensembler) carries on through the episode as lerobot keeps it. The chunk goes through the
   postprocessor (unnormalisation) and becomes the ``ActionChunk``; the arm executes
   ``min(query_interval, n_action_steps)`` of it.
3. **Missing cameras.** pi0, pi0.5 and SmolVLA build an empty camera with image mask 0 for
   every image feature absent from the batch (``_preprocess_images`` / ``prepare_images``),
   so a missing camera is left out of the batch and the spec declares ``supports_masks``
   (``missing: mask``). Every other policy reads all its image features, so a missing camera
   goes in as a zero image and ``supports_masks`` is False (``missing: zero``). pi0's and
   SmolVLA's preprocessing needs at least one image: with every camera missing, each goes
   in as a zero image (with SmolVLA's ``<key>_padding_mask`` false).
4. **Seed.** ``reset(seed)`` resets the policy (its queues) and fixes the noise: each query
   draws from torch's generator seeded with (seed, query), inside ``torch.random.fork_rng``
   so nothing else in the process is disturbed — and policy instances in one server
   (``mail serve --sessions``) do not share a stream.

Weights: ``pretrained`` (a Hub id or a local folder made by ``save_pretrained``: the policy
with its processor files) or a random initialisation from ``policy_config`` (seeded by
``init_seed``: instances made by ``mail serve`` hold the same weights), for tests and smoke
runs with no download.
"""

from __future__ import annotations

import hashlib
import json
import threading
from typing import Any, Literal

import numpy as np
from pydantic import Field, model_validator

from mail_sdk import ActionChunk, CameraSpec, FrozenModel, Observation, PolicySpec

from . import torchvision_fix

__all__ = ["LeRobotPolicy", "MASKING_POLICIES"]

IMAGE_PREFIX = "observation.images."
STATE = "observation.state"

MASKING_POLICIES = frozenset({"pi0", "pi05", "smolvla"})
"""lerobot policy types that turn an image feature absent from the batch into an empty camera
with image mask 0 (read in lerobot 0.4.4's ``modeling_pi0.py``, ``modeling_pi05.py``,
``modeling_smolvla.py``)."""

_TORCH_RNG = threading.Lock()  # torch's generator is process-wide: one query draws at a time


def image_key(key: str) -> str:
    """``wrist`` → ``observation.images.wrist``; a full key is kept."""
    return key if key.startswith(IMAGE_PREFIX) else IMAGE_PREFIX + key


class LeRobotPolicy:
    """Any LeRobot ``PreTrainedPolicy`` (ACT, Diffusion, pi0 / pi0.5, SmolVLA, GR00T, ...)."""

    class Config(FrozenModel):
        """The lerobot policy, its weights, and how the env's data maps onto its features."""

        policy_type: str = Field(description="lerobot registry name: act, diffusion, pi0, "
                                 "pi05, smolvla, ...")
        pretrained: str | None = Field(
            None, description="Hub id or local folder (save_pretrained: config, weights, "
            "processors); None: random initialisation from policy_config")
        policy_config: dict[str, Any] = Field(
            default_factory=dict, description="fields of the lerobot config class (e.g. "
            "chunk_size, n_action_steps, dim_model); with pretrained: overrides")
        init_seed: int = Field(0, description="torch seed of a random initialisation")
        cameras: tuple[CameraSpec, ...] = Field(description="env cameras, in input order")
        image_keys: dict[str, str] = Field(
            default_factory=dict, description="camera → image feature (`observation.images.` "
            "is prepended if absent); default: the camera's own name")
        proprio_parts: tuple[str, ...] | None = Field(
            None, description="named env proprio parts (EnvSpec.proprio_parts, e.g. "
            "[joint_pos, gripper_qpos]) forming the vector state_indices index; default: "
            "the env's own vector")
        state_indices: tuple[int, ...] | None = Field(
            None, description="proprio entries forming observation.state; None: all")
        state_dim: int | None = Field(None, gt=0, description="random init: observation.state "
                                      "size (default: the env's proprio, 9 on the embedded suite)")
        action_dim: int | None = Field(None, gt=0, description="random init: action size")
        missing: Literal["auto", "mask", "zero"] = Field(
            "auto", description="a missing camera: mask (left out of the batch: pi0, pi0.5, "
            "SmolVLA), zero (a zero image), auto: mask for those policy types")
        device: str = "cpu"
        robot_type: str = Field("", description="forwarded to the preprocessor (multi-"
                                "embodiment checkpoints)")

        @model_validator(mode="after")
        def _check(self) -> "LeRobotPolicy.Config":
            names = {c.name for c in self.cameras}
            extra = sorted(set(self.image_keys) - names)
            if extra:
                raise ValueError(f"image_keys names cameras {extra} that are not in cameras "
                                 f"{sorted(names)}")
            if self.pretrained is None and self.action_dim is None:
                raise ValueError("a random initialisation (no `pretrained`) needs action_dim")
            return self

    def __init__(self, config: "LeRobotPolicy.Config | None" = None, **kwargs: Any) -> None:
        self.config = c = config if config is not None else self.Config(**kwargs)
        try:
            import torch

            torchvision_fix.without_ops()
            from lerobot.policies.factory import get_policy_class, make_pre_post_processors
        except ImportError as e:
            raise ImportError(
                f"lerobot cannot be imported in this environment ({e}); it lives in its own: "
                "`bash adapters/lerobot/setup.sh`, then serve the policy from there, "
                "`.venv-lerobot/bin/mail serve lerobot --protocol openpi --config CONFIG.yaml`"
                ", and use the `openpi` policy here (preset: auto)") from None

        self._torch = torch
        self._device = torch.device(c.device)
        cls = get_policy_class(c.policy_type)
        if c.pretrained is not None:
            from lerobot.configs.policies import PreTrainedConfig

            cfg = PreTrainedConfig.from_pretrained(c.pretrained)
            for k, v in {**c.policy_config, "device": c.device}.items():
                setattr(cfg, k, v)
            self.policy = cls.from_pretrained(c.pretrained, config=cfg)
            self.pre, self.post = make_pre_post_processors(
                cfg, c.pretrained,
                preprocessor_overrides={"device_processor": {"device": c.device}})
            weights = c.pretrained
        else:
            cfg = self._random_config()
            with torch.random.fork_rng(devices=[]):
                torch.manual_seed(c.init_seed)
                self.policy = cls(cfg)
            self.pre, self.post = make_pre_post_processors(cfg)
            blob = json.dumps(c.model_dump(mode="json", exclude={"device", "missing",
                                                                 "robot_type"}),
                              sort_keys=True, default=str)
            weights = f"random-init:{hashlib.sha256(blob.encode()).hexdigest()[:16]}"
        self.policy.to(self._device).eval()
        self._keys = {cam.name: image_key(c.image_keys.get(cam.name, cam.name))
                      for cam in c.cameras}
        self._check_features(cfg)
        self._masks = c.missing == "mask" or (c.missing == "auto"
                                              and c.policy_type in MASKING_POLICIES)
        horizon = int(getattr(cfg, "n_action_steps", 1) or 1)
        self.spec = PolicySpec(
            cameras=c.cameras, action_dim=int(cfg.output_features["action"].shape[0]),
            horizon=horizon, proprio_dim=None if c.state_indices is not None else self._state_dim,
            proprio_parts=c.proprio_parts, supports_masks=self._masks, weights=weights)
        self._seed = 0

    # -- construction --------------------------------------------------------------------
    def _random_config(self) -> Any:
        from lerobot.configs.types import FeatureType, PolicyFeature
        from lerobot.policies.factory import make_policy_config

        c = self.config
        cfg = make_policy_config(c.policy_type, **{"device": c.device, **c.policy_config})
        feats = {image_key(c.image_keys.get(cam.name, cam.name)):
                 PolicyFeature(type=FeatureType.VISUAL, shape=(3, cam.height, cam.width))
                 for cam in c.cameras}
        state_dim = c.state_dim or (len(c.state_indices) if c.state_indices else 9)
        feats[STATE] = PolicyFeature(type=FeatureType.STATE, shape=(state_dim,))
        cfg.input_features = feats
        cfg.output_features = {"action": PolicyFeature(type=FeatureType.ACTION,
                                                       shape=(c.action_dim,))}
        return cfg

    def _check_features(self, cfg) -> None:
        c, where = self.config, f"lerobot policy {self.config.policy_type!r}"
        declared = dict(cfg.image_features)
        unknown = sorted(k for k in self._keys.values() if k not in declared)
        if unknown:
            raise ValueError(f"{where}: image keys {unknown} are not image features of the "
                             f"policy (it declares {sorted(declared)}); set image_keys")
        if c.policy_type not in MASKING_POLICIES:  # they resize with padding themselves
            for cam in c.cameras:
                shape = tuple(declared[self._keys[cam.name]].shape)
                if shape != (3, cam.height, cam.width):
                    raise ValueError(f"{where}: camera {cam.name!r} renders {cam.height}×"
                                     f"{cam.width} but feature {self._keys[cam.name]!r} is "
                                     f"{shape}; render at that size")
            unfed = sorted(set(declared) - set(self._keys.values()))
            if unfed:
                raise ValueError(f"{where}: image features {unfed} get no camera; map one "
                                 "with image_keys")
        state = cfg.robot_state_feature
        self._state_dim = int(state.shape[0]) if state is not None else None
        if c.state_indices is not None and self._state_dim not in (None,
                                                                   len(c.state_indices)):
            raise ValueError(f"{where}: state_indices pick {len(c.state_indices)} entries but "
                             f"observation.state has {self._state_dim}")

    # -- the Policy protocol -------------------------------------------------------------
    def reset(self, seed: int, instruction: str) -> None:  # noqa: ARG002
        """A new episode: lerobot's queues emptied, noise a function of ``seed``."""
        self.policy.reset()
        self._seed = int(seed)

    def batch(self, observation: Observation) -> dict[str, Any]:
        """The preprocessed lerobot batch for ``observation`` (step 1 of the module doc)."""
        from lerobot.policies.utils import prepare_observation_for_inference

        c = self.config
        frame: dict[str, np.ndarray] = {}
        masks: dict[str, bool] = {}
        all_missing = not any(f.available for f in observation.frames.values())
        for cam in c.cameras:
            px = observation.frames[cam.name].pixels
            if px is None and self._masks and not all_missing:
                continue  # an absent image feature: the policy adds an empty, masked camera
            frame[self._keys[cam.name]] = (np.array(px) if px is not None
                                           else np.zeros(cam.shape, np.uint8))
            masks[self._keys[cam.name]] = px is not None
        state = observation.proprio_at(c.state_indices)
        if self._state_dim is not None:
            if state.shape[0] != self._state_dim:
                raise ValueError(f"observation.state must have {self._state_dim} entries, got "
                                 f"{state.shape[0]}; set state_indices to pick them")
            frame[STATE] = np.asarray(state, np.float32)
        batch = prepare_observation_for_inference(frame, self._device,
                                                  task=observation.instruction,
                                                  robot_type=c.robot_type)
        batch = self.pre(batch)
        if self._masks and all_missing:  # SmolVLA reads per-camera padding masks
            for key, seen in masks.items():
                batch[f"{key}_padding_mask"] = self._torch.tensor([seen], device=self._device)
        return batch

    def act(self, observation: Observation) -> ActionChunk:
        torch = self._torch
        batch = self.batch(observation)
        with _TORCH_RNG, torch.random.fork_rng(devices=_cuda(self._device)), \
                torch.inference_mode():
            torch.manual_seed(self._seed * 1_000_003 + observation.query)
            queue = self._flush()
            first = self.policy.select_action(batch)
            rest = list(queue) if queue is not None else []
            if queue is not None:
                queue.clear()
            actions = torch.cat([first.reshape(1, -1)] + [a.reshape(1, -1) for a in rest])
            actions = self.post(actions)
        a = actions.detach().to("cpu", torch.float64).numpy()
        if a.shape != (self.spec.horizon, self.spec.action_dim):
            raise RuntimeError(f"lerobot policy {self.config.policy_type!r} gave a chunk of "
                               f"shape {a.shape}, expected (n_action_steps, action_dim) = "
                               f"{(self.spec.horizon, self.spec.action_dim)}")
        return ActionChunk(actions=a, metadata={"lerobot": {"policy_type":
                                                            self.config.policy_type}})

    def save_pretrained(self, path: str) -> None:
        """Write the policy (config, weights) and its pre/postprocessors into folder ``path``,
        as lerobot's ``from_pretrained`` loads them: ``pretrained: PATH`` here, or any tool
        built on lerobot (vla-eval's LeRobot bridge, ``lerobot-eval``)."""
        self.policy.save_pretrained(path)
        self.pre.save_pretrained(path)
        self.post.save_pretrained(path)

    def _flush(self):
        """Empty the policy's action queue and return it (None for a policy without one,
        e.g. ACT with temporal ensembling, which computes a chunk every call).

        lerobot keeps it as ``_action_queue`` (ACT, pi0, pi0.5, SmolVLA, GR00T) or as
        ``_queues["action"]`` beside the observation history (Diffusion, VQ-BeT, TD-MPC).
        """
        queue = getattr(self.policy, "_action_queue", None)
        if queue is None:
            queues = getattr(self.policy, "_queues", None)
            queue = queues.get("action") if isinstance(queues, dict) else None
        if queue is not None:
            queue.clear()
        return queue


def _cuda(device) -> list[int]:
    return [device.index or 0] if device.type == "cuda" else []
