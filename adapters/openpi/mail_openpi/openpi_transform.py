"""openpi-side input transform: MAIL availability flags → openpi ``image_mask`` (eq. 11).

Runs *inside an openpi policy server*, so this module needs numpy and the standard library
only (no mail_sdk, no pydantic, no websockets): copy this one file into a server image
if installing mail-openpi there is inconvenient.

The MAIL client (``mail_openpi.OpenPIPolicy``) sends, with every request, a zero image
for each unavailable camera and the per-camera availability flags under the key
:data:`AVAILABILITY_KEY`::

    request["observation/availability"] = {"observation/image": np.True_,
                                           "observation/wrist_image": np.False_, ...}

(keys are the request's image keys). openpi's robot ``Inputs`` transforms build a fresh
dict and drop unknown keys, so the flags must be read *before* them: wrap the Inputs
transform in :class:`MaskMissingCameras`, which sets ``image_mask[name] = False`` (and the
image to zeros) for every unavailable camera. A MINT-fine-tuned pi0 / pi0.5 then excludes
those cameras' tokens from attention, which is how the policy learned to act without them::

    from mail_openpi.openpi_transform import MaskMissingCameras, ROBOCASA365_IMAGE_NAMES
    data_transforms = _transforms.Group(
        inputs=[MaskMissingCameras(RoboCasaInputs(model_type), ROBOCASA365_IMAGE_NAMES)],
        outputs=[RoboCasaOutputs()])

pi0-FAST: openpi's Inputs transforms leave padding images *unmasked* for FAST models
(``image_mask`` True on a zero image: "We don't mask out padding images for FAST models"),
and a FAST checkpoint is trained that way; ``MaskMissingCameras(..., model_type="pi0_fast")``
follows it: a missing camera becomes a zero image with its mask left as the Inputs
transform set it.

If the server applies a ``RepackTransform`` first, keep the flags in its structure
(the flattened form ``"observation/availability/<image key>"`` is read as well).
"""

from __future__ import annotations

import dataclasses
import enum
from typing import Any, Callable, Mapping

import numpy as np

__all__ = ["AVAILABILITY_KEY", "ROBOCASA365_IMAGE_NAMES", "read_availability",
           "apply_image_masks", "MaskMissingCameras", "MODEL_TYPES"]

AVAILABILITY_KEY = "observation/availability"
"""Request key of the per-camera availability flags (request image key → bool)."""

ROBOCASA365_IMAGE_NAMES: Mapping[str, str] = {
    "observation/image": "base_0_rgb",
    "observation/wrist_image": "left_wrist_0_rgb",
    "observation/right_image": "right_wrist_0_rgb",
}
"""Request image key → pi0 image slot, for the mail-openpi ``robocasa365`` preset.

This is the slot assignment of a RoboCasa365 Inputs transform that puts the left agent
view in the base slot, the wrist in the left-wrist slot and the right agent view in the
right-wrist slot; pass your own mapping if your Inputs transform assigns them otherwise.
"""


def read_availability(data: Mapping[str, Any], key: str = AVAILABILITY_KEY) -> dict[str, bool]:
    """The flags of a request: ``{image key: available}``; ``{}`` when none were sent.

    Accepts the nested form ``data[key] = {image_key: flag}`` and the flattened form
    ``data[key + "/" + image_key] = flag`` that openpi's ``flatten_dict`` produces.
    """
    flags: dict[str, bool] = {}
    nested = data.get(key)
    if nested is not None:
        if not isinstance(nested, Mapping):
            raise ValueError(f"{key!r} must map image keys to booleans, got "
                             f"{type(nested).__name__}")
        flags.update({str(k): _flag(v, f"{key}[{k!r}]") for k, v in nested.items()})
    prefix = key + "/"
    for k, v in data.items():
        if isinstance(k, str) and k.startswith(prefix):
            flags[k[len(prefix):]] = _flag(v, k)
    return flags


def _flag(value: Any, where: str) -> bool:
    a = np.asarray(value)
    if a.size != 1 or a.dtype.kind not in "biu":
        raise ValueError(f"availability flag {where} must be one boolean, got "
                         f"{a.dtype} of shape {a.shape}")
    return bool(a.reshape(()))


def apply_image_masks(inputs: dict, flags: Mapping[str, bool],
                      image_names: Mapping[str, str], *, mask: bool = True) -> dict:
    """Mask the unavailable cameras of an Inputs transform's output, in place.

    Args:
        inputs: output of an openpi Inputs transform, with ``"image"`` and (optionally)
            ``"image_mask"`` dicts keyed by model image name.
        flags: ``{request image key: available}`` from :func:`read_availability`.
        image_names: request image key → model image name (e.g. ``"base_0_rgb"``).
        mask: set ``image_mask[name] = False`` for unavailable cameras (pi0 / pi0.5); False
            keeps the Inputs transform's mask (pi0-FAST's padding convention).

    Returns:
        ``inputs``, with a zero image (and, with ``mask``, ``image_mask[name] = False``)
        for each camera whose flag is false. Available cameras keep the mask the Inputs
        transform chose.
    """
    unknown = sorted(set(flags) - set(image_names))
    if unknown:
        raise ValueError(f"availability flags for {unknown} but image_names maps only "
                         f"{sorted(image_names)}; extend image_names")
    images = inputs.get("image")
    if not isinstance(images, dict):
        raise ValueError("the Inputs transform output has no 'image' dict to mask")
    masks = inputs.setdefault("image_mask", {})
    for request_key, available in flags.items():
        name = image_names[request_key]
        if name not in images:
            raise ValueError(f"image_names maps {request_key!r} to {name!r}, which the Inputs "
                             f"transform did not produce (it has {sorted(images)})")
        if not available:
            # Zero placeholder plus mask 0: the pixels cannot matter (eq. 11).
            images[name] = np.zeros_like(np.asarray(images[name]))
            if mask:
                masks[name] = np.False_
            else:
                masks.setdefault(name, np.True_)
        else:
            masks.setdefault(name, np.True_)
    return inputs


@dataclasses.dataclass(frozen=True)
class MaskMissingCameras:
    """Wrap an openpi Inputs transform so MAIL availability flags become ``image_mask``.

    Attributes:
        inner: the robot's Inputs transform (any ``dict -> dict`` callable).
        image_names: request image key → model image name.
        key: where the flags are in the request (:data:`AVAILABILITY_KEY`).
        model_type: openpi's model type (``"pi0"``, ``"pi05"``, ``"pi0_fast"``, or its
            ``ModelType``); under ``pi0_fast`` missing cameras are zeroed, not masked.
    """

    inner: Callable[[dict], dict]
    image_names: Mapping[str, str] = dataclasses.field(
        default_factory=lambda: dict(ROBOCASA365_IMAGE_NAMES))
    key: str = AVAILABILITY_KEY
    model_type: Any = "pi0"

    def __post_init__(self) -> None:
        if _model_type(self.model_type) not in MODEL_TYPES:
            raise ValueError(f"model_type {self.model_type!r}: expected one of {MODEL_TYPES}")

    def __call__(self, data: dict) -> dict:
        flags = read_availability(data, self.key)
        prefix = self.key + "/"
        rest = {k: v for k, v in data.items()
                if k != self.key and not (isinstance(k, str) and k.startswith(prefix))}
        return apply_image_masks(self.inner(rest), flags, self.image_names,
                                 mask=_model_type(self.model_type) != "pi0_fast")


MODEL_TYPES = ("pi0", "pi05", "pi0_fast")
"""openpi's ``ModelType`` values."""


def _model_type(model_type: Any) -> str:
    return str(model_type.value if isinstance(model_type, enum.Enum) else model_type)
