# The two commands of the README: `make run` (the main job) and `make test`.
# Both set up what they need first (scripts/setup.sh) and are safe to run twice.
VENV := .venv
BIN := $(VENV)/bin
EPISODES ?= 20
SEED ?= 0
DEMO_EPISODES ?= 200
WORKERS ?= 2

.PHONY: setup run test bench demos clean

setup:
	@bash scripts/setup.sh

run: setup
	$(BIN)/dthrl expert --task stack --backend maniskill --episodes $(EPISODES) --seed $(SEED)
	$(BIN)/dthrl expert --task sort --backend maniskill --episodes $(EPISODES) --seed $(SEED)

test: setup
	$(BIN)/python -m pytest

bench: setup
	$(BIN)/dthrl bench

# Mixed-quality ManiSkill demonstrations of both tasks and their training dataset (docs/demonstrations.md).
# An interrupted collection continues where it stopped; finished files are not made again.
demos: runs/datasets/maniskill.h5

runs/demos/%_maniskill.h5: | setup
	$(BIN)/dthrl collect --task $* --backend maniskill --episodes $(DEMO_EPISODES) --expert-fraction 0.05 \
		--workers $(WORKERS) --seed $(SEED) --out $@ --resume

runs/datasets/maniskill.h5: runs/demos/stack_maniskill.h5 runs/demos/sort_maniskill.h5
	$(BIN)/dthrl convert dataset $^ --out $@ --overwrite

clean:
	rm -rf $(VENV) .pytest_cache *.egg-info
