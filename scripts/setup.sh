#!/usr/bin/env bash
# Set up a fresh machine: Debian packages for offscreen MuJoCo rendering, a virtualenv in
# .venv, torch's CPU wheel first (a bare `torch` requirement would pull a CUDA build), then
# the core and every plugin distribution of this repository in editable mode.
# Test-only plugin distributions go to .test-plugins/, outside the venv: the test suite puts
# that folder on its path, so they never show up in this environment's `mail plugins`.
set -euo pipefail
cd "$(dirname "$0")/.."

if command -v apt-get >/dev/null 2>&1 && [ "$(id -u)" = 0 ]; then
  export DEBIAN_FRONTEND=noninteractive
  apt-get update -qq
  apt-get install -y -qq --no-install-recommends libegl1 libegl-mesa0 libgl1-mesa-dri libosmesa6 >/dev/null
fi

PY=${PYTHON:-python3}
[ -x .venv/bin/python ] || "$PY" -m venv .venv
. .venv/bin/activate
pip install -q --upgrade pip
pip install -q torch==2.13.0
# robosuite pulls opencv-python (non-headless) and mink (numpy<2). We keep the headless OpenCV:
# both wheels share one cv2/ folder, so the GUI build is removed and headless reinstalled.
pip install -q "numpy<2" mujoco==3.3.7 robosuite==1.5.2
pip install -q -e ".[ray,report,test]" -e "envs/robosuite[embedded]" -e envs/robocasa \
  -e policies/reference -e adapters/openpi -e adapters/groot -e predictors/flow \
  -e "predictors/persistworld[tiny]" -e gates
# openpi-server: the real upstream server the mail-openpi tests talk to; its own pins are only
# openpi-client and websockets, which the line above already installed.
pip install -q --no-deps openpi-server==0.1.0
pip uninstall -y -q opencv-python || true
pip install -q --force-reinstall --no-deps opencv-python-headless==4.11.0.86
rm -rf .test-plugins
pip install -q --no-deps --no-compile --target .test-plugins \
  tests/plugin_fixture examples/custom_adapter examples/custom_world_model
# The embedded suite's simulator in its own environment too (docs/simulator-environments.md):
# the second interpreter of the env-boundary tests.
bash envs/robosuite/setup.sh
python -c "import cv2, mujoco, robosuite, torch, mail_sdk; print('setup ok: mail-sdk', mail_sdk.__version__, 'torch', torch.__version__, 'mujoco', mujoco.__version__)"
