"""MAIL SDK: MAIL-Bench (how a VLA policy copes when a camera dies mid-task) and MINT (the fix).

Importing this package loads no plugin and no model code; ``make_*`` loads plugins lazily.
"""

from . import _blas  # noqa: F401  (first: it must run before numpy loads)
from .errors import MailError
from .plugins import (
    PluginError,
    get_manager,
    make_env,
    make_gate,
    make_policy,
    make_predictor,
    make_suite,
)
from .protocols import (
    Batched,
    Closeable,
    Env,
    EnvSpec,
    Forkable,
    Gate,
    Instructed,
    NamedProprio,
    Policy,
    PolicySpec,
    Prediction,
    Predictor,
    Privileged,
    Scene,
    Suite,
    TaskSpec,
    Verdict,
)
from .types import (
    CELLS,
    ONSETS,
    ActionChunk,
    CameraSpec,
    Cell,
    Condition,
    Frame,
    FrozenModel,
    Observation,
    Provenance,
    Role,
    onset_step,
)

from .logs import install as _install_logs

_install_logs()  # a worker of a `mail run` keeps library chatter in the run's log (logs.py)

__version__ = "0.1.0"

__all__ = [
    "CELLS", "ONSETS", "ActionChunk", "Batched", "CameraSpec", "Cell", "Closeable", "Condition", "Env",
    "EnvSpec", "Forkable", "Frame", "FrozenModel", "Gate", "Instructed", "MailError",
    "NamedProprio", "Observation", "Policy", "PolicySpec", "Prediction", "Predictor", "PluginError",
    "Privileged", "Provenance", "Role", "Scene", "Suite", "TaskSpec", "Verdict",
    "get_manager", "make_env", "make_gate", "make_policy", "make_predictor", "make_suite",
    "onset_step",
]
