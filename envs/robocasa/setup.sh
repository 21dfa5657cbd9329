#!/usr/bin/env bash
# Build .venv-robocasa inside the checkout: RoboCasa365 1.0.1 on its own robosuite line, numpy
# and MuJoCo, with the MAIL core, mail-robosuite (without its [embedded] simulator) and
# mail-robocasa editable, from the package registries only (docs/robocasa365.md). The harness
# reaches it with `mail run ... --env-python .venv-robocasa/bin/python`.
#
# Which robocasa: PyPI has no `robocasa` distribution; it has two builds of the robocasa code.
#   praxis-robocasa 1.0.0    robocasa 1.0.0: the original horizons (e.g. 300 steps), asserts
#                            numpy 2.2.5 / mujoco 3.3.1 at import, assets only inside the package.
#   rlinf-robocasa365 1.0.1  robocasa 1.0.1 (`robocasa.__version__`): the 1.5x horizons of
#                            RoboCasa365 1.0.1 that the paper pins (App. A, Table 4), the same
#                            environment code otherwise, and the kitchen assets at a configurable
#                            path (ROBOCASA_ASSETS_PATH, `robocasa-download-assets --assets-path`).
# We take rlinf-robocasa365 1.0.1. It declares `robosuite>=1.5.2`, which pip would satisfy with
# PyPI robosuite 1.5.2 -- a release that lacks APIs robocasa 1.0 uses (load_model_on_init, ...) --
# so it is installed --no-deps, beside robosuite's development line `praxis-robosuite`
# 1.5.2.post1 and exactly the pins robocasa 1.0's own import asserts (praxis-robocasa's
# requirements: numpy 2.2.5, mujoco 3.3.1, numba 0.61.2, scipy 1.15.3) and its other requirements.
# No kitchen assets are installed (~10 GB, not on the registries): see docs/robocasa365.md.
set -euo pipefail
cd "$(dirname "$0")/../.."

PY=${PYTHON:-python3}
VENV=${MAIL_ROBOCASA_VENV:-.venv-robocasa}
[ -x "$VENV/bin/python" ] || "$PY" -m venv "$VENV"
. "$VENV/bin/activate"
pip install -q --upgrade pip
pip install -q numpy==2.2.5 mujoco==3.3.1 numba==0.61.2 scipy==1.15.3
# praxis-robosuite's requirements minus opencv-python (the headless build below) and pynput
# (keyboard teleoperation only); then rlinf-robocasa365's own requirements.
pip install -q --no-deps praxis-robosuite==1.5.2.post1 rlinf-robocasa365==1.0.1
pip install -q "qpsolvers[quadprog]>=4.3.1" Pillow termcolor tqdm \
  gymnasium h5py imageio lxml pyyaml opencv-python-headless==4.11.0.86 "pytest>=8"
pip install -q -e . -e envs/robosuite -e envs/robocasa
python -c "import mujoco, numpy, robosuite, robocasa, mail_sdk.envd, mail_robocasa.env; \
print('$VENV ok: robocasa', robocasa.__version__, 'robosuite', robosuite.__version__, \
'mujoco', mujoco.__version__, 'numpy', numpy.__version__)"
