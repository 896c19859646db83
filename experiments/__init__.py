"""``dthrl reproduce``: the paper's experiments and ours on this project's data and primitives,
written to ``docs/RESULTS.md`` (one page, regenerated as a whole) with PNG figures.

    dthrl reproduce                 # full size (make reproduce): every piece not yet in results/records
    dthrl reproduce --store-only    # the page from the committed records alone; what they lack is listed as pending
    dthrl reproduce --quick         # smoke-run sizes, into runs/results_quick (make reproduce-quick)
    dthrl reproduce --sections generalization --out runs/results/GEN.md   # some sections, one page of its own

What it runs, in this order (every piece is a record in ``results/records``, so a rerun, an
interrupted run or a fresh clone only does what is missing; a training run is reused for the same
config and dataset spec, an evaluation for the same training record and settings):

1. **The main comparison** (``seeded``): every contender (MTGC-DT with the oracle and the data
   distance, ``goal``, the goal-seeing ``rtg``, MLP + relabelling + PEL, step-filtered BC, BC,
   filtered BC, BC + relabelling, HAC offline with and without the detour reward; the planner as the
   upper bound) on the same ManiSkill dataset (``demo_episodes`` per task, collected where missing)
   and primitives, two tuning candidates each scored on ``seeded_tune_episodes`` tuning episodes per
   task, the chosen one trained with ``training_seeds`` seeds, each evaluated on 50 scenes of its
   own per task, greedy and at temperature 1; intervals over training seeds, rliable's IQM and
   ``goal_pel`` paired against the best other contender.
2. **Learning curves** of ``curve_contenders`` over training seeds, and ``goal_pel``'s seeds in
   robosuite (across simulators: trained on ManiSkill data).
3. **Settings with headroom** (``plan.headroom_settings``): ``headroom_contenders``' chosen
   candidates retrained with ``headroom_seeds`` seeds on held-out goals, with 30 % injected
   grasp/placement failures, on 20 episodes per task, and with no expert episodes.
4. **Zero-shot to more cubes** (``generalization``): the object-centric MTGC-DT trained on 3- and
   4-cube scenes with ``generalization_seeds`` seeds, evaluated at 3-6 cubes (robosuite at 5) and
   on held-out 3-cube goals; the fixed model at 3 cubes and the planner beside them.
5. **HAC online** (``hac_online_rows``): trained online in the symbolic backend (``training_seeds``
   seeds) and in ManiSkill (``hac_online_seeds``), as is and with the demonstrations in its buffer.
6. The peer benchmark (``policies.experiments.model_bench``) when ``transformers`` is installed.
7. ``RESULTS.md``, its figures, and the quoted result blocks of README and docs (``blocks``).

The package: ``plan`` (what runs: sizes, datasets, runs), ``seeded`` (the main comparison's
contenders and protocol), ``generalization`` (the zero-shot section), ``pipeline`` (the sections in
order; ``run_reproduce``), ``scheduler`` (each piece served from the record store or made),
``making`` (how a missing piece is made), ``costs`` (what pieces cost; the estimate of what is
missing), ``figures`` (the PNGs) and ``report`` (``RESULTS.md``).
"""

from experiments.figures import plot_comparison
from experiments.making import ensure_dataset, train_run
from experiments.pipeline import run_reproduce
from experiments.plan import (
    BACKEND_LABEL,
    BASE_EXPERT_FRACTION,
    SHORT,
    SMALL_EVALUATION,
    TASK_ORDER,
    DataSpec,
    ResultsPlan,
    RunSpec,
    demo_path,
    find_report,
    run_config,
)
from experiments.report import write_markdown
from experiments.seeded import contenders, run_seeded_comparison
from experiments.settings import FRESH_BASE_SEED, SCENE_OFFSET, TUNE_BASE_SEED
from policies.experiments.records import machine_description, software_description

__all__ = [
    "BACKEND_LABEL", "BASE_EXPERT_FRACTION", "FRESH_BASE_SEED", "SCENE_OFFSET", "SHORT", "SMALL_EVALUATION", "TASK_ORDER", "TUNE_BASE_SEED",
    "DataSpec", "ResultsPlan", "RunSpec", "demo_path", "ensure_dataset", "find_report", "contenders",
    "machine_description", "plot_comparison", "run_config",
    "run_reproduce", "run_seeded_comparison", "software_description", "train_run", "write_markdown",
]
