#!/usr/bin/env bash
# Build .venv-lerobot: lerobot 0.4.4 + the MAIL core + mail-lerobot (+ mail-openpi, so that
# `mail serve lerobot --protocol openpi` runs there), all from the package registries.
#
# lerobot 0.4.4 pins torch < 2.11 and torchvision < 0.26; on this project's machines the one
# CPU torch wheel is 2.13.0 (any other is a multi-GB CUDA download). lerobot's policy code
# runs on it unchanged (adapters/lerobot/tests), so lerobot is installed without its pins
# (--no-deps) and beside it exactly the dependencies that importing and building its policies
# needs (lerobot's own version ranges). The PyPI torchvision wheel's compiled ops do not load
# beside CPU torch; mail_lerobot/torchvision_fix.py explains why that does not matter for
# policies, and a .pth line applies it to every program in the environment.
set -euo pipefail
cd "$(dirname "$0")/../.."

PY=${PYTHON:-python3}
VENV=${MAIL_LEROBOT_VENV:-.venv-lerobot}
[ -x "$VENV/bin/python" ] || "$PY" -m venv "$VENV"
. "$VENV/bin/activate"
pip install -q --upgrade pip
pip install -q torch==2.13.0 torchvision==0.28.0
pip install -q --no-deps lerobot==0.4.4
pip install -q "datasets>=4,<5" "diffusers>=0.27.2,<0.36" "accelerate>=1.10,<2" \
  "huggingface-hub>=0.34.2,<0.36" "draccus==0.10.0" "einops>=0.8,<0.9" "safetensors" \
  "imageio>=2.34,<3" "av>=15,<16" "gymnasium>=1.1.1,<2" "deepdiff>=7.0.1,<9" \
  "pyserial>=3.5,<4" "termcolor>=2.4,<4" "packaging>=24.2,<26" "jsonlines>=4,<5"
pip install -q "pytest>=8"  # adapters/lerobot/tests/test_policy.py runs here
pip install -q -e . -e adapters/openpi -e adapters/lerobot
SITE=$(python -c "import sysconfig; print(sysconfig.get_paths()['purelib'])")
echo "import mail_lerobot.torchvision_fix as f; f.install()" > "$SITE/zz-mail-lerobot-torchvision.pth"
python -c "import torch, lerobot; from lerobot.policies.factory import get_policy_class; \
get_policy_class('act'); get_policy_class('diffusion'); \
print('lerobot setup ok:', lerobot.__version__, 'torch', torch.__version__)"
