"""Let torchvision's Python layer import beside the CPU torch wheel (the standard library
only until torchvision is imported, so a ``.pth`` line may load it at every start).

PyPI's torchvision wheels link CUDA torch; beside the CPU torch wheel their compiled ``_C``
library fails to load, and torchvision 0.28's ``_meta_registrations`` then registers fake
kernels for ``torchvision::nms`` / ``qnms``, which do not exist, and fails at import.
:func:`without_ops` declares the two schemas first so torchvision imports; lerobot's policies
use torchvision's models and layers, never those detection ops (calling one raises: no
kernel). ``bash adapters/lerobot/setup.sh`` installs :func:`install` in .venv-lerobot through a
``.pth`` line, so every program there (vla-eval's LeRobot bridge, lerobot's scripts) gets it
on its first ``import torchvision``.
"""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

__all__ = ["install", "without_ops"]

_libraries: list = []  # a torch Library lives as long as its object; [] until declared
_checked = False


def without_ops() -> None:
    """Declare torchvision's ``nms`` / ``qnms`` schemas if its ``_C`` library cannot load
    (once per process; nothing to do once torchvision is imported)."""
    global _checked
    if _checked or "torchvision" in sys.modules:
        return
    _checked = True  # before find_spec, which may enter _BeforeTorchvision
    spec = importlib.util.find_spec("torchvision")
    if spec is None or spec.origin is None:
        return
    import torch

    libs = sorted(Path(spec.origin).parent.glob("_C*.so"))
    try:
        if libs:
            torch.ops.load_library(str(libs[0]))
            return
    except OSError:
        pass
    lib = torch.library.Library("torchvision", "FRAGMENT")
    for op in ("nms", "qnms"):
        lib.define(f"{op}(Tensor dets, Tensor scores, float iou_threshold) -> Tensor")
    _libraries.append(lib)


class _BeforeTorchvision:
    """A meta-path hook that runs :func:`without_ops` once, just before torchvision imports."""

    def find_spec(self, name, path=None, target=None):  # noqa: ARG002
        if name == "torchvision":
            sys.meta_path.remove(self)
            without_ops()
        return None  # the import itself goes on as usual


def install() -> None:
    if not any(isinstance(f, _BeforeTorchvision) for f in sys.meta_path):
        sys.meta_path.insert(0, _BeforeTorchvision())
