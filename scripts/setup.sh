#!/usr/bin/env bash
# One-shot set-up on a fresh Debian machine: system GL libraries for headless rendering,
# a virtualenv in .venv, PyTorch's CPU build first (so nothing pulls a CUDA build), then the project.
set -euo pipefail
cd "$(dirname "$0")/.."

# mosquitto: the MQTT broker of the VDA 5050 twin (started by the commands/tests as a child process, never as a service)
GL_PACKAGES="libegl1 libegl-mesa0 libgl1-mesa-dri libosmesa6 mosquitto"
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
    echo "setup: please install the Debian packages:$missing (headless OpenGL for video rendering; mosquitto for the VDA 5050 twin)" >&2
  fi
fi

PY=${PYTHON:-python3}
[ -x .venv/bin/python ] || "$PY" -m venv .venv
. .venv/bin/activate
python -m pip install -q --upgrade pip
# PyTorch first, pinned: pip then keeps it when it installs the project (whose range allows it), so nothing pulls
# another build.  Plain PyPI's Linux wheel of a torch version may be the CUDA build (GBs of nvidia-* wheels);
# a CPU wheel already in pip's cache or a local wheelhouse is what `torch==2.13.0` takes on the dev machines.
# On a stock machine, point TORCH_INDEX_URL at PyTorch's CPU index to get the CPU build from there:
#   TORCH_INDEX_URL=https://download.pytorch.org/whl/cpu bash scripts/setup.sh
TORCH_VERSION=2.13.0
if [ -n "${TORCH_INDEX_URL:-}" ]; then
  python -m pip install -q "torch==$TORCH_VERSION" --index-url "$TORCH_INDEX_URL"
else
  python -m pip install -q "torch==$TORCH_VERSION"
fi
python - "$TORCH_VERSION" <<'PY'
import sys

import torch

want, have = sys.argv[1], torch.__version__
if have.split("+")[0] != want:
    sys.exit(f"setup: torch {have} is installed, the project pins {want}")
if torch.version.cuda is not None:
    print(f"setup: note: torch {have} is a CUDA {torch.version.cuda} build; the project needs only the CPU build "
          "(TORCH_INDEX_URL=https://download.pytorch.org/whl/cpu bash scripts/setup.sh installs it)", file=sys.stderr)
PY
# the dev tools, and the ray extra (tests/test_eval_ray.py: a Ray run equals the process pool case by case)
python -m pip install -q -e ".[dev,ray]"
# the rerun CLI prints a telemetry notice until analytics are disabled once
rerun analytics disable >/dev/null 2>&1 || true
echo "setup: done ($(python --version), torch $(python -c 'import torch; print(torch.__version__, "CPU" if torch.version.cuda is None else "CUDA " + torch.version.cuda)'))"
