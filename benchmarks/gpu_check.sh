#!/usr/bin/env bash
# GPU check (issues 15, 26) on a machine without a package registry: installs only from the
# bundle (benchmarks/gpu_bundle.sh made it here), puts this checkout on PYTHONPATH, then runs
# benchmarks/gpu_check.py (the paper presets on CUDA + AMP, test figures, YOLACT++ vs Mask R-CNN
# FPS at 550², a 2-process DDP run). ≤ 8 min on an H100-class GPU at the default 200 steps.
#
#   bash benchmarks/gpu_check.sh [--bundle DIR] [--python PY] [--work DIR] [gpu_check.py options]
#   bash benchmarks/gpu_check.sh --device cpu --steps 2      # the dry run, here on the CPU
#   .venv/bin/python benchmarks/gpu_bundle.py dry-run        # the same, in a venv that has
#                                                           # only the GPU machine's packages
#
# --bundle: the bundle folder (default .gpu); --wheels: the wheels to install (default
# BUNDLE/wheels; the dry run on another Python passes its own); --python: the interpreter that has torch
# (default python3); --work: runs and figures (default $OUT when set, else /tmp/clutterkit_gpu).
# Figures go to WORK/gpu_check.json. Other options (--device, --steps, --batch, --models) go
# to gpu_check.py.
set -euo pipefail
cd "$(dirname "$0")/.."
bundle=.gpu
wheels=
python=python3
work="${OUT:-/tmp/clutterkit_gpu}"
rest=()
while [ $# -gt 0 ]; do
    case "$1" in
        --bundle) bundle="$2"; shift 2 ;;
        --wheels) wheels="$2"; shift 2 ;;
        --python) python="$2"; shift 2 ;;
        --work) work="$2"; shift 2 ;;
        *) rest+=("$1"); shift ;;
    esac
done
wheels="${wheels:-$bundle/wheels}"
if ! compgen -G "$wheels/*.whl" >/dev/null; then
    echo "error: no wheels in $wheels: make the bundle first (bash benchmarks/gpu_bundle.sh)" >&2
    exit 2
fi
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv,noheader 2>/dev/null || true
site="$work/site"
mkdir -p "$work"
"$python" -m pip install -q --no-index --no-deps --no-compile --no-cache-dir --upgrade \
    --target "$site" "$wheels"/*.whl
"$python" -c "import sys; sys.path.insert(0, 'benchmarks'); import gpu_bundle; gpu_bundle.link_project(__import__('pathlib').Path(sys.argv[1]))" "$site"
export PYTHONPATH="$site${PYTHONPATH:+:$PYTHONPATH}" PYOPENGL_PLATFORM=egl
"$python" benchmarks/gpu_check.py --bundle "$bundle" --work "$work" --json "$work/gpu_check.json" ${rest[@]+"${rest[@]}"}
