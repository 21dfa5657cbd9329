#!/usr/bin/env bash
# Build .venv-robosuite inside the checkout: the embedded suite's simulator in its own Python
# environment (docs/simulator-environments.md), from the package registries only. The harness
# reaches it with `mail run ... --env-python .venv-robosuite/bin/python`.
# Other simulators copy this file: envs/<name>/setup.sh builds .venv-<name> with their pins.
set -euo pipefail
cd "$(dirname "$0")/../.."

PY=${PYTHON:-python3}
VENV=.venv-robosuite
[ -x "$VENV/bin/python" ] || "$PY" -m venv "$VENV"
"$VENV/bin/python" -m pip install -q --upgrade pip
# robosuite pulls opencv-python (non-headless) and mink (numpy<2): keep the headless OpenCV.
"$VENV/bin/python" -m pip install -q "numpy<2" mujoco==3.3.7 robosuite==1.5.2
"$VENV/bin/python" -m pip install -q -e . -e envs/robosuite
"$VENV/bin/python" -m pip uninstall -y -q opencv-python || true
"$VENV/bin/python" -m pip install -q --force-reinstall --no-deps opencv-python-headless==4.11.0.86
"$VENV/bin/python" -c "import mujoco, robosuite, mail_sdk.envd, mail_robosuite; print('$VENV ok: mail-sdk', mail_sdk.__version__, 'mujoco', mujoco.__version__)"
