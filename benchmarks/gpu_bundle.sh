#!/usr/bin/env bash
# Makes the GPU check's bundle here (issue 26): sets up .venv when absent, then runs
# benchmarks/gpu_bundle.py build (small cucumber, plant and YCB-grasp sets made with the
# generators, cp312 wheels of what the GPU machine lacks, the sizes; exits 2 over 60 MiB).
#   bash benchmarks/gpu_bundle.sh [--out .gpu] [--cucumbers N] [--plants N] [--ycb N] [--fresh]
set -euo pipefail
cd "$(dirname "$0")/.."
make -s install
PYOPENGL_PLATFORM="${PYOPENGL_PLATFORM:-egl}" .venv/bin/python benchmarks/gpu_bundle.py build "$@"
