# The two commands of the README: `make run` (the main job) and `make test`.
# Both set up what they need first (scripts/setup.sh) and are safe to run twice.
VENV := .venv
BIN := $(VENV)/bin
EPISODES ?= 20
SEED ?= 0

.PHONY: setup run test bench clean

setup:
	@bash scripts/setup.sh

run: setup
	$(BIN)/dthrl expert --task stack --backend maniskill --episodes $(EPISODES) --seed $(SEED)
	$(BIN)/dthrl expert --task sort --backend maniskill --episodes $(EPISODES) --seed $(SEED)

test: setup
	$(BIN)/python -m pytest

bench: setup
	$(BIN)/dthrl bench

clean:
	rm -rf $(VENV) .pytest_cache *.egg-info
