# The README's commands. `make test` does the whole set-up on a fresh machine.
PYTHON ?= python3.11
VENV   ?= .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed

.PHONY: setup test bench train clean

STEPS ?= 80000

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

# The main job: train the shipped CPU preset (zoo_configs/rainbow.yml) for SEEDS (one thread
# each, checkpoints, resumable: rerun the same command after a kill), then the paper's protocol
# (100 layouts x 100 steps) on each seed's final model against greedy, plain play
# (results/main_seeds) and with the test-time loop breaker (results/main_seeds_break_loops),
# and the report over seeds (rliable IQM, probability of improvement over greedy).
SEEDS ?= 0 1 2
SEED_ZIPS = $(foreach s,$(SEEDS),logs/main_seeds/seed$(s)/rainbow/SearchCoverage-v0_1/SearchCoverage-v0.zip)
EVAL      = $(PY) -m sb3_pointcloud evaluate --env SearchCoverage-v0 --episodes 100 --steps 100
train: $(STAMP)
	STEPS=$(STEPS) PY=$(PY) bash scripts/main_seeds.sh $(SEEDS)
	$(EVAL) --out results/main_seeds --agents greedy $(SEED_ZIPS)
	$(PY) scripts/main_report.py results/main_seeds --reference greedy --models '*seed*'
	$(EVAL) --out results/main_seeds_break_loops --break-loops --agents greedy $(SEED_ZIPS)

clean:
	rm -rf $(VENV) build *.egg-info
