# clutterkit — the two commands: `make demo` (the main job on built-in defaults) and
# `make test` (the test suite). Both create .venv and install the project when needed.

PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
CLI    := $(VENV)/bin/clutterkit
DEMO   := demo_out
export PYOPENGL_PLATFORM ?= egl

.PHONY: demo test test-matrix gpu-bundle gpu-dry-run lint bench cards install install-dev clean

$(PY):
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip

$(VENV)/.installed: pyproject.toml | $(PY)
	$(PY) -m pip install -q -e .
	touch $@

$(VENV)/.installed-dev: pyproject.toml | $(PY)
	$(PY) -m pip install -q -e ".[dev]"
	touch $@ $(VENV)/.installed

install: $(VENV)/.installed
install-dev: $(VENV)/.installed-dev

demo: $(VENV)/.installed
	@echo "== 1/6 plant cuttings: 48 composites with OoS control (seed 002)"
	$(CLI) synth plants --out $(DEMO)/plants --num 48 --workers 2 --overwrite
	$(CLI) show $(DEMO)/plants --num 16 --out $(DEMO)/plants_sheet.png --overwrite
	@echo "== 2/6 YCB objects, piled, textured backgrounds (seed 001)"
	$(CLI) synth ycb --out $(DEMO)/ycb --num 9 --workers 2 --set scenes=piled --set background=textured --overwrite
	$(CLI) show $(DEMO)/ycb --num 9 --out $(DEMO)/ycb_sheet.png --overwrite
	@echo "== 3/6 cucumber piles: 80 piles of up to 12, RGB-D + F-RGBD (seed 000)"
	$(CLI) synth cucumbers --out $(DEMO)/cucumbers --num 80 --workers 2 --set pile.max=12 --overwrite
	$(CLI) show $(DEMO)/cucumbers --num 9 --out $(DEMO)/cucumbers_sheet.png --overwrite
	@echo "== 4/6 train the tiny Mask R-CNN on the cucumber piles (CPU, random weights, 600 steps with flips: about 5 min)"
	$(CLI) train maskrcnn --data $(DEMO)/cucumbers --out $(DEMO)/run_maskrcnn --config configs/train/tiny.yaml --device cpu --overwrite --set max_steps=600 --set augment=flip
	@echo "== 5/6 predict the test split (8 piles) and print its AP table"
	$(CLI) predict $(DEMO)/run_maskrcnn --split test --out $(DEMO)/pred_maskrcnn --device cpu --overwrite --ap
	@echo "== 6/6 evaluate: metrics.json, report.md, report.html"
	$(CLI) evaluate $(DEMO)/pred_maskrcnn --data $(DEMO)/cucumbers --split test --out $(DEMO)/eval_maskrcnn --overwrite
	@echo "demo: datasets in $(DEMO)/{plants,ycb,cucumbers} (cards inside), sheets $(DEMO)/*_sheet.png, report $(DEMO)/eval_maskrcnn/report.html"

test: $(VENV)/.installed-dev
	$(PY) -m pytest

# Not part of `make test`: the learning tests on other CPU kernel paths, thread counts and
# seeds, once with a model that cannot learn, and the generators' bytes under the same
# settings (30-60 min on 2 cores, mostly the ATen default cells). See tests/cpu_matrix.py.
test-matrix: $(VENV)/.installed-dev
	$(PY) tests/cpu_matrix.py learning --jobs 2
	$(PY) tests/cpu_matrix.py datasets --jobs 2

# The GPU check's bundle (.gpu/: small datasets and the wheels a GPU machine without network
# lacks) and the check's dry run on this CPU in a venv with only that machine's packages
# (README, "On a GPU machine without network"). .ci/run runs gpu-dry-run after test.
gpu-bundle: $(VENV)/.installed
	$(PY) benchmarks/gpu_bundle.py build

gpu-dry-run: gpu-bundle
	$(PY) benchmarks/gpu_bundle.py dry-run

lint: $(VENV)/.installed-dev
	$(VENV)/bin/ruff check clutterkit synth train evaluate grasp experiment sim benchmarks tests

bench: $(VENV)/.installed
	$(PY) benchmarks/synth_plants.py
	$(PY) benchmarks/synth_cucumbers.py
	$(PY) benchmarks/synth_ycb.py
	$(PY) benchmarks/synth_sim.py
	$(PY) benchmarks/train_step.py
	$(PY) benchmarks/infer_fps.py
	$(PY) benchmarks/adaptis_infer.py --threads 1 --clock cpu
	$(PY) benchmarks/evaluate.py --num 500 --size 256
	$(PY) benchmarks/cip.py
	$(PY) benchmarks/sim_trials.py

cards: $(VENV)/.installed
	rm -rf $(DEMO)/cards_plants
	$(CLI) synth plants --out $(DEMO)/cards_plants --num 200 --seed 0 --workers 2 --quiet
	cp $(DEMO)/cards_plants/card.md data_cards/plants.md
	@echo "wrote data_cards/plants.md"

clean:
	rm -rf $(DEMO) .pytest_cache .ruff_cache .gpu-dry
