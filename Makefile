# The two commands of the README: `make run` (the main job) and `make test`.
# Both set up what they need first (scripts/setup.sh) and are safe to run twice.
VENV := .venv
BIN := $(VENV)/bin
EPISODES ?= 20
SEED ?= 0
DEMO_EPISODES ?= 200
WORKERS ?= 2

.PHONY: setup run expert test bench demos demos-robosuite reproduce reproduce-quick peer bench-model primitive primitive-eval clean

setup:
	@bash scripts/setup.sh

# The main job: demonstrations (200 per task, 5 % expert) -> training dataset -> MTGC-DT goal_pel
# -> evaluation in ManiSkill, 40 seeds x 5 episodes per task. Finished steps are reused; interrupted ones resume.
TRAIN_STEPS ?= 3000
EVAL_SEEDS ?= 40
EVAL_EPISODES ?= 5
RUN_DIR := runs/train/goal_pel

run: $(RUN_DIR)/ckpt.pt
	$(BIN)/dthrl eval --checkpoint $(RUN_DIR)/ckpt.pt --backend maniskill --task both \
		--episodes $(EVAL_EPISODES) --seeds $(EVAL_SEEDS) --workers $(WORKERS)

$(RUN_DIR)/ckpt.pt: runs/datasets/maniskill.h5
	$(BIN)/dthrl train --dataset $< --variant goal_pel --steps $(TRAIN_STEPS) --out $(RUN_DIR) --resume

expert: setup
	$(BIN)/dthrl expert --task stack --backend maniskill --episodes $(EPISODES) --seed $(SEED)
	$(BIN)/dthrl expert --task sort --backend maniskill --episodes $(EPISODES) --seed $(SEED)

# Lint (ruff, configured in pyproject.toml), then every test in 2 processes (pytest-xdist; the
# simulators run single-threaded, so 2 cores halve the wall time); `pytest -m "not sim"` is the fast part.
TEST_PROCESSES ?= 2
test: setup
	$(BIN)/ruff check .
	$(BIN)/python -m pytest -n $(TEST_PROCESSES)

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

# The same demonstrations recorded in robosuite, and their training dataset.
demos-robosuite: runs/datasets/robosuite.h5

runs/demos/%_robosuite.hdf5: | setup
	$(BIN)/dthrl collect --task $* --backend robosuite --episodes $(DEMO_EPISODES) --expert-fraction 0.05 \
		--workers $(WORKERS) --seed $(SEED) --out $@ --resume

runs/datasets/robosuite.h5: runs/demos/stack_robosuite.hdf5 runs/demos/sort_robosuite.hdf5
	$(BIN)/dthrl convert dataset $^ --out $@ --overwrite

# docs/RESULTS.md and docs/figures/: `dthrl reproduce` runs every piece of the protocol that the record
# store (results/records, committed) lacks: collects the data, trains and tunes every method, evaluates
# them, runs the peer benchmark, records each piece as it finishes, and regenerates the page and the
# result blocks quoted in README and docs (`dthrl reproduce --store-only`: from the records alone).
reproduce: demos peer
	$(BIN)/dthrl reproduce --workers $(WORKERS)

# The same pipeline at smoke-run sizes, with its own small datasets, into runs/results_quick.
reproduce-quick: setup
	$(BIN)/dthrl reproduce --quick --no-bench --workers $(WORKERS)

# The peer of the model benchmark (transformers), installed only for it.
peer: setup
	@$(BIN)/python -c "import transformers" 2>/dev/null || $(BIN)/pip install --quiet --disable-pip-version-check -e '.[peer]'

bench-model: demos peer
	$(BIN)/dthrl bench-model

# The learned approach primitive (docs/learned_primitive.md): PPO training (resumable; ~40 min on
# 2 cores), then every figure of its results: learned vs scripted approach on 200 random targets,
# the expert with the learned approach and with perception in both simulators, the camera's error.
PRIMITIVE_DIR := runs/primitives/approach
PRIMITIVE_STEPS ?= 200000
EXPERT_EPISODES ?= 200
RS_EXPERT_EPISODES ?= 100

primitive: setup
	$(BIN)/dthrl train-primitive --timesteps $(PRIMITIVE_STEPS) --out $(PRIMITIVE_DIR) --resume --workers $(WORKERS)

primitive-eval: setup
	$(BIN)/dthrl eval-primitive --targets 200
	$(BIN)/dthrl eval-perception --task both --backend maniskill --scenes 200
	$(BIN)/dthrl eval-perception --task both --backend robosuite --scenes 200
	for mode in "--approach scripted" "--approach learned" "--perception camera" "--approach learned --perception camera"; do \
		$(BIN)/dthrl expert --task both --backend maniskill --episodes $(EXPERT_EPISODES) --workers $(WORKERS) $$mode; \
		$(BIN)/dthrl expert --task both --backend robosuite --episodes $(RS_EXPERT_EPISODES) --workers $(WORKERS) $$mode; \
	done

clean:
	rm -rf $(VENV) .pytest_cache *.egg-info
