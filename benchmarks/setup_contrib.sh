#!/usr/bin/env bash
# Optional: a separate interpreter that runs the baselines with opencv-contrib's trackers
# (KCF, CSRT, MOSSE, MedianFlow, TLD, Boosting). It lives in out/venv-contrib, apart from
# .venv, because opencv-contrib-python-headless and opencv-python-headless install the same
# cv2 module: with both in one env, removing or upgrading either one breaks or silently
# replaces the other. The baselines need only numpy and OpenCV, so this env has nothing else.
# `python -m benchmarks.run_all` uses out/venv-contrib/bin/python when it exists.
set -euo pipefail
cd "$(dirname "$0")/.."
python3 -m venv out/venv-contrib
out/venv-contrib/bin/python -m pip install -q --upgrade pip
out/venv-contrib/bin/python -m pip install -q numpy "opencv-contrib-python-headless==5.1.0.95"
PYTHONPATH=. out/venv-contrib/bin/python -m benchmarks.baselines --list
