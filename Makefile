# The README's commands. `make test` does the whole set-up on a fresh machine.
PYTHON ?= python3.11
VENV   ?= .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed

.PHONY: setup test bench train clean

STEPS ?=
PRESET ?=

$(PY):
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip

# torch is pinned first, so the package's own `torch>=` range is already met by the
# CPU build and pip never reaches for a multi-GB CUDA wheel.
$(STAMP): $(PY) pyproject.toml
	$(PY) -m pip install --quiet torch==2.13.0
	$(PY) -m pip install --quiet -e ".[test]"
	touch $(STAMP)

setup: $(STAMP)

test: $(STAMP)
	$(PY) -m ruff check .
	$(PY) -m pytest -q

bench: $(STAMP)
	$(PY) benchmarks/env_step.py
	$(PY) benchmarks/learner_update.py
	$(PY) benchmarks/replay_memory.py

# The main job (python -m sb3_pointcloud main-job): train the shipped default (zoo_configs/rainbow.yml)
# for SEEDS, one process per core and one torch thread each, resumable (rerun after a kill); then
# the protocol (100 layouts x 100 steps) for each seed's final model and for greedy, and one table
# (steps 5, 20, 50, 100 and the area, each seed's CPU-minutes). Everything goes to runs/main
# (ignored by git). `make train SEEDS=0 STEPS=6000` is the smoke test. STEPS defaults to the
# section's n_timesteps; PRESET=NAME trains a `NAME-SearchCoverage-v0` ablation (give it its own OUT).
SEEDS ?= 0 1 2 3 4
OUT   ?= runs/main
train: $(STAMP)
	$(PY) -m sb3_pointcloud main-job --seeds $(SEEDS) --out $(OUT) $(if $(STEPS),--steps $(STEPS)) $(if $(PRESET),--preset $(PRESET))

clean:
	rm -rf $(VENV) build *.egg-info
