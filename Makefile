# The README's commands. `make test` does the whole set-up on a fresh machine.
PYTHON ?= python3.11
VENV   ?= .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed

.PHONY: setup test bench train clean

STEPS ?= 50000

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

# The main job: train the shipped CPU preset (zoo_configs/rainbow.yml) for SEEDS (checkpoints,
# resumable: rerun the same command after a kill), then the paper's protocol (100 layouts x 100
# steps) on each seed's final model, plain play (results/main_seeds/seed<S>), the report over
# seeds against greedy (results/baselines; rliable IQM, probability of improvement), and the
# same with the test-time gain-first rule at 4 points (results/main_seeds_gain_first).
SEEDS ?= 0 1 2 3 4
EVAL      = $(PY) -m sb3_pointcloud evaluate --env SearchCoverage-v0 --episodes 100 --steps 100 --overwrite
# The seeds train two at a time, one per core (one thread each: small tensors gain little from a
# second one; more processes than cores only stretch each run's CPU time).
train: $(STAMP)
	mkdir -p logs
	printf '%s\n' $(SEEDS) | xargs -P 2 -I{} sh -c 'STEPS=$(STEPS) PY=$(PY) bash scripts/main_seeds.sh {} > logs/main_seed{}.log 2>&1'
	PY=$(PY) bash scripts/eval_seeds.sh $(SEEDS)
	$(PY) scripts/main_report.py results/baselines $(foreach s,$(SEEDS),results/main_seeds/seed$(s)) \
		--reference greedy --models '*seed*' --out results/main_seeds
	for s in $(SEEDS); do $(EVAL) --gain-first 4 --agents logs/main_seeds/seed$$s.zip --out results/main_seeds_gain_first/seed$$s; done
	$(PY) scripts/main_report.py results/baselines $(foreach s,$(SEEDS),results/main_seeds_gain_first/seed$(s)) \
		--reference greedy --models '*seed*' --out results/main_seeds_gain_first

clean:
	rm -rf $(VENV) build *.egg-info
