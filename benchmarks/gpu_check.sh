#!/usr/bin/env bash
# GPU check (issue 15): sets up .venv when absent, then runs benchmarks/gpu_check.py (CUDA + AMP
# training of each model's paper preset, test AP50 after those steps, YOLACT++ vs Mask R-CNN FPS
# at 550², peak GPU memory). ≤ 8 min on an H100-class GPU.
#   bash benchmarks/gpu_check.sh [WORK] [extra gpu_check.py options]
# Figures go to WORK/gpu_check.json (WORK defaults to $OUT when set, else /tmp/clutterkit_gpu).
set -euo pipefail
cd "$(dirname "$0")/.."
work="${1:-${OUT:-/tmp/clutterkit_gpu}}"
shift || true
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv,noheader || true
make -s install
.venv/bin/python benchmarks/gpu_check.py --work "$work" --json "$work/gpu_check.json" "$@"
