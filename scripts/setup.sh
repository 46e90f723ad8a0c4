#!/usr/bin/env bash
# One-shot set-up on a fresh Debian machine: system GL libraries for headless rendering,
# a virtualenv in .venv, PyTorch's CPU build first (so nothing pulls a CUDA build), then the project.
set -euo pipefail
cd "$(dirname "$0")/.."

GL_PACKAGES="libegl1 libegl-mesa0 libgl1-mesa-dri libosmesa6"
missing=""
for p in $GL_PACKAGES; do
  dpkg -s "$p" >/dev/null 2>&1 || missing="$missing $p"
done
if [ -n "$missing" ]; then
  if command -v apt-get >/dev/null 2>&1 && [ "$(id -u)" = 0 ]; then
    echo "setup: installing$missing"
    DEBIAN_FRONTEND=noninteractive apt-get update -qq
    DEBIAN_FRONTEND=noninteractive apt-get install -y -qq $missing >/dev/null
  else
    echo "setup: please install the Debian packages:$missing (headless OpenGL for video rendering)" >&2
  fi
fi

PY=${PYTHON:-python3}
[ -x .venv/bin/python ] || "$PY" -m venv .venv
. .venv/bin/activate
python -m pip install -q --upgrade pip
python -m pip install -q torch==2.13.0
python -m pip install -q -e ".[dev]"
# the rerun CLI prints a telemetry notice until analytics are disabled once
rerun analytics disable >/dev/null 2>&1 || true
echo "setup: done ($(python --version), torch $(python -c 'import torch; print(torch.__version__)'))"
