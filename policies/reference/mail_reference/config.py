"""The reference model's architecture as data (stored inside every checkpoint)."""

from __future__ import annotations

from pydantic import Field, model_validator

from mail_sdk.types import CameraSpec, FrozenModel, Role


class ModelConfig(FrozenModel):
    """Architecture of the reference VLA (App. B masking; ~0.7 M parameters by default).

    ``cameras`` are the environment's camera names with their roles, in input order. The
    policy declares them at ``camera_size``² and the encoder works at ``image_size``².
    """

    cameras: tuple[CameraSpec, ...] = (
        CameraSpec(name="robot0_eye_in_hand", role=Role.WRIST),
        CameraSpec(name="agentview", role=Role.THIRD_PERSON),
        CameraSpec(name="sideview", role=Role.THIRD_PERSON),
    )
    image_size: int = Field(64, ge=16, description="encoder input side; frames are downsampled to it")
    proprio_dim: int = Field(9, gt=0)
    action_dim: int = Field(7, gt=0)
    horizon: int = Field(16, gt=0, description="action chunk h (Table 5: 16 for GR00T N1.5)")
    d_model: int = Field(128, gt=0)
    n_layers: int = Field(3, gt=0)
    n_heads: int = Field(4, gt=0)
    ffn: int = Field(256, gt=0)
    grid: int = Field(4, gt=0, description="visual tokens per camera = grid²")
    vocab: int = Field(512, gt=0, description="hash buckets of instruction words")
    head_hidden: int = Field(512, gt=0)

    @model_validator(mode="after")
    def _check(self) -> "ModelConfig":
        if not self.cameras:
            raise ValueError("ModelConfig.cameras is empty: the reference policy needs ≥ 1 camera")
        if self.d_model % self.n_heads:
            raise ValueError(f"d_model {self.d_model} is not divisible by n_heads {self.n_heads}")
        if self.image_size % 8 or (self.image_size // 8) % self.grid:
            raise ValueError(f"image_size {self.image_size} must be a multiple of 8 whose /8 "
                             f"feature map divides into a {self.grid}×{self.grid} grid")
        return self

    @property
    def camera_names(self) -> tuple[str, ...]:
        return tuple(c.name for c in self.cameras)
