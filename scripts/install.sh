#!/usr/bin/env bash
# Install lfd-nemo from nothing into ./.venv: system GL libraries for headless MuJoCo
# rendering, the CPU build of torch, then the project with its extras (`ray` included, so
# that CI runs tests/test_ray.py).
# Safe to re-run: every step is skipped or a no-op when already done.
set -euo pipefail
cd "$(dirname "$0")/.."

gl_pkgs=(libegl1 libegl-mesa0 libgl1-mesa-dri libosmesa6)
missing=()
for p in "${gl_pkgs[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
if [ ${#missing[@]} -gt 0 ]; then
  if command -v apt-get >/dev/null 2>&1; then
    sudo=""; [ "$(id -u)" -ne 0 ] && sudo="sudo"
    echo "install.sh: installing ${missing[*]} (headless OpenGL for the MuJoCo demo renderer)"
    $sudo apt-get update -qq
    DEBIAN_FRONTEND=noninteractive $sudo apt-get install -y -qq "${missing[@]}" >/dev/null
  else
    echo "install.sh: no apt-get; install EGL or OSMesa yourself for 'lfd-nemo render-demos'" >&2
  fi
fi

python3 -m venv .venv
.venv/bin/python -m pip install -q --upgrade pip
# torch first, pinned: a bare `torch` requirement would pull a multi-GB CUDA build. Where the
# package index's torch 2.13.0 is itself the CUDA build (public PyPI on Linux), name a CPU
# index: LFD_NEMO_TORCH_INDEX=https://download.pytorch.org/whl/cpu bash scripts/install.sh
torch_index=()
[ -n "${LFD_NEMO_TORCH_INDEX:-}" ] && torch_index=(--index-url "$LFD_NEMO_TORCH_INDEX")
# (the ${a[@]+...} form: bash before 4.4, macOS's, calls an empty array unbound under set -u)
.venv/bin/python -m pip install -q ${torch_index[@]+"${torch_index[@]}"} "torch==2.13.0"
.venv/bin/python -m pip install -q -e ".[sim,lerobot,onnx,ray,dev]"
echo "install.sh: ready: $(.venv/bin/lfd-nemo --version)"
