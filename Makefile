# The README's commands. `make test` does the whole set-up on a fresh machine.
PYTHON ?= python3.11
VENV   ?= .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed

.PHONY: setup test bench train clean

ALGO  ?= rainbow
STEPS ?= 100000
PARAMS ?=
RUNS  := logs/main/$(ALGO)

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

# The main job: train the CPU preset (progress bar, periodic masked evaluation, checkpoints),
# then the paper's protocol against the baselines for the final model and the zoo's best_model:
# deterministic (results/main) and with the episode memory of --break-loops (results/main_break_loops).
# `make train ALGO=masked_dqn STEPS=200000 PARAMS="-params gamma:0.99"` changes it; an interrupted
# run resumes with `make train RESUME=logs/main/rainbow/SearchCoverage-v0_1` (-n stays the total).
MAIN_ENV := --env SearchCoverage-v0
LAST_RUN  = $$(ls -dv $(RUNS)/SearchCoverage-v0_* | tail -1)
EVAL      = $(PY) -m sb3_pointcloud evaluate --env SearchCoverage-v0 --episodes 100 --steps 100
train: $(STAMP)
	$(PY) -m sb3_pointcloud train --algo $(ALGO) $(MAIN_ENV) -n $(STEPS) -f logs/main $(PARAMS) \
		--progress --eval-freq 10000 --eval-episodes 10 --save-freq 50000 --seed 0 \
		$(if $(RESUME),-i $(RESUME)/checkpoint/model.zip)
	d=$(LAST_RUN); $(EVAL) --out results/main \
		--agents greedy frontier lawnmower random $$d/SearchCoverage-v0.zip $$d/best_model.zip
	d=$(LAST_RUN); $(EVAL) --out results/main_break_loops --break-loops \
		--agents greedy $$d/SearchCoverage-v0.zip $$d/best_model.zip

clean:
	rm -rf $(VENV) build *.egg-info
