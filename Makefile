# The README's commands. `make test` does the whole set-up on a fresh machine.
PYTHON ?= python3.11
VENV   ?= .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed

.PHONY: setup test bench train clean

ALGO  ?= rainbow
STEPS ?= 150000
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
	$(PY) -m pytest -q

bench: $(STAMP)
	$(PY) benchmarks/env_step.py
	$(PY) benchmarks/learner_update.py
	$(PY) benchmarks/replay_memory.py

# The main job: train the CPU preset (progress bar, periodic masked evaluation, checkpoints),
# then the paper's protocol against the baselines for the final model and the zoo's best_model,
# deterministic (results/main) and epsilon-greedy at 0.05 (results/main_eps). Training episodes
# are 100 steps, as long as the evaluation's. `make train ALGO=masked_dqn STEPS=200000` changes it;
# an interrupted run resumes with `make train RESUME=logs/main/rainbow/SearchCoverage-v0_1`.
MAIN_ENV := --env SearchCoverage-v0 --env-kwargs max_episode_steps:100
LAST_RUN  = $$(ls -dv $(RUNS)/SearchCoverage-v0_* | tail -1)
train: $(STAMP)
	$(PY) -m sb3_pointcloud train --algo $(ALGO) $(MAIN_ENV) -n $(STEPS) -f logs/main $(PARAMS) \
		--progress --eval-freq 10000 --eval-episodes 10 --save-freq 50000 --seed 0 \
		$(if $(RESUME),-i $(RESUME)/checkpoint/model.zip)
	d=$(LAST_RUN); $(PY) -m sb3_pointcloud evaluate --env SearchCoverage-v0 --episodes 100 --steps 100 \
		--out results/main --agents greedy frontier lawnmower random $$d/SearchCoverage-v0.zip $$d/best_model.zip
	d=$(LAST_RUN); $(PY) -m sb3_pointcloud evaluate --env SearchCoverage-v0 --episodes 100 --steps 100 \
		--out results/main_eps --epsilon 0.05 --agents greedy $$d/SearchCoverage-v0.zip $$d/best_model.zip

clean:
	rm -rf $(VENV) build *.egg-info
