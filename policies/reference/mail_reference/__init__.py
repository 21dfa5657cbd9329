"""The reference VLA policy: a small pixel transformer that runs (and trains) on a laptop CPU.

Per-camera visual tokens from a small image encoder, a proprioception token, an instruction
token and an availability token go through a small transformer; a readout token predicts an
action chunk of h = 16. Missing cameras follow the paper's Appendix B exactly: availability
flag 0, a zero placeholder in the image slot, and their visual tokens excluded through the
attention mask (eq. 11).

Modules (torch is imported only by ``model``, ``policy`` and ``train``):
    config      pydantic model of the architecture (no torch)
    preprocess  numpy image resizing shared by the policy and the demonstration recorder
    model       the torch module
    policy      the ``reference`` Policy plugin
    train       the trainer behind ``mail train``
"""

from pathlib import Path

CHECKPOINT_DIR = Path(__file__).parent / "checkpoints"
SHIPPED = ("base", "clean-ft", "mvft")
"""Names of the shipped checkpoints: ``Config(checkpoint="base")`` resolves to CHECKPOINT_DIR."""


def resolve_checkpoint(name_or_path: str) -> Path:
    """A shipped checkpoint name (``base``, ``clean-ft``, ``mvft``) or a path → an existing file.

    Raises:
        FileNotFoundError: naming what was looked for and what is shipped.
    """
    p = Path(name_or_path).expanduser()
    if name_or_path in SHIPPED:
        p = CHECKPOINT_DIR / f"{name_or_path}.pt"
    if not p.is_file():
        have = sorted(f.stem for f in CHECKPOINT_DIR.glob("*.pt"))
        raise FileNotFoundError(
            f"reference checkpoint {name_or_path!r}: no file at {p}. Shipped checkpoints are "
            f"{', '.join(have) or '(none yet: run `mail train`)'}; or pass a path to a .pt file.")
    return p
