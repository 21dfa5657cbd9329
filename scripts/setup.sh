#!/usr/bin/env bash
# Set up a fresh machine: Debian packages for offscreen MuJoCo rendering, a virtualenv in
# .venv, torch's CPU wheel first (a bare `torch` requirement would pull a CUDA build), then
# the core and every plugin distribution of this repository in editable mode.
#
#   bash scripts/setup.sh            what `mail demo` and your own runs need
#   bash scripts/setup.sh --tests    also what the test suite needs: the test extras, the
#                                    upstream peers (openpi-server, vla-eval), the test-only
#                                    plugins and the simulator / policy-stack environments
#                                    (.venv-robosuite, .venv-lerobot, .venv-robocasa,
#                                    .venv-libero)
# Test-only plugins go to .test-plugins/, outside the venv: the test suite puts that folder on
# its path, so they never show up in this environment's `mail plugins`.
set -euo pipefail
cd "$(dirname "$0")/.."
TESTS=0
for a in "$@"; do
  case "$a" in
    --tests) TESTS=1 ;;
    *) echo "usage: bash scripts/setup.sh [--tests]" >&2; exit 2 ;;
  esac
done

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
EXTRAS="ray,report"
[ "$TESTS" = 1 ] && EXTRAS="$EXTRAS,test"
pip install -q -e ".[$EXTRAS]" -e "envs/robosuite[embedded]" -e envs/robocasa \
  -e policies/reference -e adapters/openpi -e adapters/groot -e adapters/lerobot \
  -e adapters/vla_eval -e predictors/flow -e "predictors/persistworld[tiny]" -e gates \
  -e envs/libero
pip uninstall -y -q opencv-python || true
pip install -q --force-reinstall --no-deps opencv-python-headless==4.11.0.86

if [ "$TESTS" = 1 ]; then
  # The real upstream peers of the adapter tests, without their pins: openpi-server needs only
  # openpi-client and websockets; vla-eval's server code needs anyio besides what is here.
  pip install -q --no-deps openpi-server==0.1.0 vla-eval==0.8.0
  pip install -q "anyio>=4"
  rm -rf .test-plugins
  pip install -q --no-deps --no-compile --target .test-plugins \
    tests/plugin_fixture examples/custom_adapter examples/custom_world_model
  # Other Python environments the tests talk to (docs/simulator-environments.md): the
  # embedded suite's simulator in a child interpreter, LeRobot on its own pins, real robocasa
  # (no kitchen assets) and LIBERO with the scenes of the task its scripted expert solves.
  bash envs/robosuite/setup.sh
  bash adapters/lerobot/setup.sh
  bash envs/robocasa/setup.sh
  bash envs/libero/setup.sh libero-spatial \
    --task pick_up_the_black_bowl_between_the_plate_and_the_ramekin_and_place_it_on_the_plate
fi
python -c "import cv2, mujoco, robosuite, torch, mail_sdk; print('setup ok: mail-sdk', mail_sdk.__version__, 'torch', torch.__version__, 'mujoco', mujoco.__version__)"
