#!/usr/bin/env bash
# Set up everything the workflow and its tests need, from a machine with only Python:
# the system library Open3D loads (libusb-1.0-0), a virtual environment .venv with the CPU
# build of PyTorch (torch==2.13.0) and the pinned packages of envs/requirements.txt, and this
# package in editable mode. Safe to run again.
set -euo pipefail
cd "$(dirname "$0")/.."
PYTHON=${PYTHON:-python3}

if ! ldconfig -p 2>/dev/null | grep -q 'libusb-1.0.so.0'; then
  if [ "$(id -u)" = 0 ]; then
    apt-get update -qq
    DEBIAN_FRONTEND=noninteractive apt-get install -y -qq libusb-1.0-0 >/dev/null
  else
    echo "setup: Open3D needs libusb-1.0-0; run: sudo apt-get install -y libusb-1.0-0" >&2
    exit 1
  fi
fi

[ -x .venv/bin/python ] || "$PYTHON" -m venv .venv
.venv/bin/python -m pip install --quiet --upgrade pip
# The CPU build first, pinned: a loose torch requirement would pull a multi-GB CUDA build.
.venv/bin/python -m pip install --quiet torch==2.13.0
.venv/bin/python -m pip install --quiet -r envs/requirements.txt
.venv/bin/python -m pip install --quiet --no-deps -e .
.venv/bin/python -c "import cv2, open3d, pycolmap, torch; print('setup: ok, torch', torch.__version__)"
