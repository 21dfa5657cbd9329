"""The openpi-side transform: availability flags → image_mask (eq. 11), numpy only."""

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from mail_openpi.openpi_transform import (AVAILABILITY_KEY, ROBOCASA365_IMAGE_NAMES,
                                          MaskMissingCameras, read_availability)

TRANSFORM = Path(__file__).parents[1] / "mail_openpi" / "openpi_transform.py"


def robocasa_inputs(data: dict) -> dict:
    """Stands in for an openpi robot Inputs transform: builds a fresh dict, drops the rest."""
    return {"state": np.asarray(data["observation/state"]),
            "image": {"base_0_rgb": data["observation/image"],
                      "left_wrist_0_rgb": data["observation/wrist_image"],
                      "right_wrist_0_rgb": data["observation/right_image"]},
            "image_mask": {"base_0_rgb": np.True_, "left_wrist_0_rgb": np.True_,
                           "right_wrist_0_rgb": np.True_},
            "prompt": data["prompt"]}


def request(wrist_available: bool, wrist_value: int = 7) -> dict:
    img = np.full((224, 224, 3), 100, np.uint8)
    return {"observation/image": img, "observation/right_image": img + 1,
            "observation/wrist_image": np.full((224, 224, 3), wrist_value, np.uint8),
            "observation/state": np.zeros(16), "prompt": "open the drawer",
            AVAILABILITY_KEY: {"observation/image": np.True_,
                               "observation/right_image": np.True_,
                               "observation/wrist_image": np.bool_(wrist_available)}}


def test_unavailable_camera_is_masked_and_zeroed():
    out = MaskMissingCameras(robocasa_inputs, ROBOCASA365_IMAGE_NAMES)(request(False))
    assert out["image_mask"]["left_wrist_0_rgb"] is np.False_
    assert not out["image"]["left_wrist_0_rgb"].any()
    assert out["image_mask"]["base_0_rgb"] is np.True_
    assert (out["image"]["base_0_rgb"] == 100).all()
    assert AVAILABILITY_KEY not in out


def test_masked_pixels_cannot_reach_the_model():
    """Eq. 11: with m = 0, what the camera showed leaves the model inputs unchanged."""
    t = MaskMissingCameras(robocasa_inputs, ROBOCASA365_IMAGE_NAMES)
    a, b = t(request(False, wrist_value=0)), t(request(False, wrist_value=255))
    for name in a["image"]:
        np.testing.assert_array_equal(a["image"][name], b["image"][name])
    assert a["image_mask"] == b["image_mask"]
    c = t(request(True, wrist_value=255))  # and an available camera does reach it
    assert (c["image"]["left_wrist_0_rgb"] == 255).all() and c["image_mask"]["left_wrist_0_rgb"]


def test_no_flags_means_inner_transform_unchanged():
    req = request(True)
    del req[AVAILABILITY_KEY]
    out = MaskMissingCameras(robocasa_inputs, ROBOCASA365_IMAGE_NAMES)(req)
    assert all(bool(m) for m in out["image_mask"].values())


def test_flattened_flags_are_read():
    data = {f"{AVAILABILITY_KEY}/observation/wrist_image": np.False_,
            f"{AVAILABILITY_KEY}/observation/image": np.array(True)}
    assert read_availability(data) == {"observation/wrist_image": False,
                                       "observation/image": True}


def test_unknown_camera_flag_is_an_error_naming_it():
    req = request(True)
    req[AVAILABILITY_KEY]["observation/top_image"] = np.False_
    with pytest.raises(ValueError, match=r"\['observation/top_image'\].*extend image_names"):
        MaskMissingCameras(robocasa_inputs, ROBOCASA365_IMAGE_NAMES)(req)


def test_bad_flag_value_is_an_error():
    with pytest.raises(ValueError, match="must be one boolean"):
        read_availability({AVAILABILITY_KEY: {"observation/image": np.zeros(3)}})


def test_importable_without_mail_sdk_or_its_dependencies():
    """Inside an openpi server: numpy only — mail_sdk, pydantic, msgpack, websockets absent."""
    code = f"""
import importlib.abc, importlib.util, sys
class Block(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if name.split('.')[0] in ('mail_sdk', 'mail_openpi', 'pydantic', 'msgpack',
                                  'websockets', 'PIL', 'torch', 'yaml'):
            raise ImportError('blocked ' + name)
sys.meta_path.insert(0, Block())
spec = importlib.util.spec_from_file_location('openpi_transform', {str(TRANSFORM)!r})
mod = importlib.util.module_from_spec(spec); sys.modules['openpi_transform'] = mod
spec.loader.exec_module(mod)
import numpy as np
out = mod.apply_image_masks({{'image': {{'base_0_rgb': np.ones((2, 2, 3), np.uint8)}}}},
                            {{'observation/image': False}}, {{'observation/image': 'base_0_rgb'}})
assert out['image_mask']['base_0_rgb'] is np.False_ and not out['image']['base_0_rgb'].any()
print('ok')
"""
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == "ok"


def droid_fast_inputs(data: dict) -> dict:
    """openpi's DroidInputs under ModelType.PI0_FAST: the padding slot base_1_rgb is a zero
    image that stays *unmasked* — FAST checkpoints are trained that way."""
    base = data["observation/exterior_image_1_left"]
    return {"image": {"base_0_rgb": base, "base_1_rgb": np.zeros_like(base),
                      "wrist_0_rgb": data["observation/wrist_image_left"]},
            "image_mask": {"base_0_rgb": np.True_, "base_1_rgb": np.True_,
                           "wrist_0_rgb": np.True_}}


DROID_FAST_NAMES = {"observation/exterior_image_1_left": "base_0_rgb",
                    "observation/wrist_image_left": "wrist_0_rgb"}


@pytest.mark.parametrize("model_type, wrist_mask", [("pi0_fast", True), ("pi0", False),
                                                    ("pi05", False)])
def test_pi0_fast_follows_openpis_convention_missing_cameras_zeroed_not_masked(model_type,
                                                                             wrist_mask):
    img = np.full((224, 224, 3), 90, np.uint8)
    data = {"observation/exterior_image_1_left": img, "observation/wrist_image_left": img + 1,
            AVAILABILITY_KEY: {"observation/exterior_image_1_left": np.True_,
                               "observation/wrist_image_left": np.False_}}
    out = MaskMissingCameras(droid_fast_inputs, DROID_FAST_NAMES, model_type=model_type)(data)
    assert bool(out["image_mask"]["wrist_0_rgb"]) is wrist_mask
    assert not out["image"]["wrist_0_rgb"].any()  # zero placeholder either way
    assert bool(out["image_mask"]["base_0_rgb"]) and out["image"]["base_0_rgb"].mean() == 90


def test_model_type_accepts_openpis_enum_and_refuses_unknown_ones():
    import enum

    class ModelType(enum.Enum):  # openpi.models.model.ModelType's values
        PI0 = "pi0"
        PI0_FAST = "pi0_fast"
        PI05 = "pi05"

    t = MaskMissingCameras(droid_fast_inputs, DROID_FAST_NAMES, model_type=ModelType.PI0_FAST)
    img = np.ones((4, 4, 3), np.uint8)
    out = t({"observation/exterior_image_1_left": img, "observation/wrist_image_left": img,
             AVAILABILITY_KEY: {"observation/wrist_image_left": np.False_}})
    assert out["image_mask"]["wrist_0_rgb"]
    with pytest.raises(ValueError, match="model_type 'pi1'"):
        MaskMissingCameras(droid_fast_inputs, DROID_FAST_NAMES, model_type="pi1")
