"""``dthrl reproduce``: the paper's experiments on this project's data and primitives, written to
``docs/RESULTS.md`` with PNG figures.

    dthrl reproduce                 # full size (make results): estimated 25 h on 2 cores from nothing
    dthrl reproduce --quick         # smoke-run sizes, into runs/results_quick (make results-quick)

What it runs, in this order (every piece is cached under ``--runs``, so a rerun or an interrupted
run only does what is missing; a finished training run is reused only for the same config and
dataset, an evaluation only for the same checkpoint bytes and settings):

1. **Data**: the mixed-quality demonstrations of both tasks (``demo_episodes`` per task, 5 % expert,
   25 % expert with detours, the rest random; seed 0: the files ``make demos`` and
   ``make demos-robosuite`` make), in ManiSkill and robosuite, and their training datasets;
   collected only where missing.
2. **MTGC-DT**: ``rtg``, ``goal`` and ``goal_pel`` on the ManiSkill dataset with learning curves,
   ``goal_pel`` on the robosuite dataset, and ``goal_pel`` without hindsight relabelling and without
   the task embedding (ablations of our additions); each evaluated ``seeds`` x ``episodes`` per task,
   ``goal_pel`` of each simulator in both.
3. **The main comparison** (``seeded``): every contender (MTGC-DT with the oracle and the data
   distance, ``goal``, the goal-seeing ``rtg``, MLP + relabelling + PEL, step-filtered BC, BC,
   filtered BC, BC + relabelling, HAC offline with and without the detour reward; the planner as the
   upper bound) on the same ManiSkill dataset and primitives, two tuning candidates each scored on
   ``seeded_tune_episodes`` tuning episodes per task, the chosen one trained with
   ``training_seeds`` seeds, each evaluated on fresh seeds; means with 95 % bootstrap intervals over
   training seeds, and ``goal_pel`` paired against the best other contender.
3b. **Settings with headroom** (``plan.headroom_settings``): every contender's chosen candidate
   retrained with ``headroom_seeds`` seeds on held-out goals (evaluated only on unseen goals),
   with injected grasp/placement failures at 10 % and 30 % (data and evaluation), on 20 and 50
   episodes per task, and with no expert episodes; the planner on the same episodes.
3c. **Zero-shot to more cubes** (``generalization``): the object-centric MTGC-DT trained on 3- and
   4-cube scenes of both tasks with ``generalization_seeds`` seeds, with its memoryless
   counterpart, evaluated in ManiSkill at 3-6 cubes (robosuite at 5), and on held-out 3-cube goals;
   the fixed model at 3 cubes and the planner beside them.
4. **HAC online** in ManiSkill (its environment-step budget ``hac_env_steps`` macro steps, one
   run with a learning curve), evaluated on the comparison's fresh seeds.
5. **Robustness**: ``goal_pel`` trained on datasets with a lower or higher expert share
   (``expert_fractions``) and with macro-action noise (``noises``), evaluated ``seeds`` x ``comparison_episodes``.
6. The peer benchmark (``policies.experiments.model_bench``) when ``transformers`` is installed.
7. ``RESULTS.md`` and the figures ``learning_curves.png`` (MTGC-DT variants), ``dthrl_vs_hac.png``,
   ``comparison.png``, ``headroom.png`` (success per setting), ``generalization.png`` (success vs
   number of cubes) and ``robustness.png``.

The package: ``plan`` (what runs: sizes, datasets, runs), ``seeded`` (the main comparison's
contenders and protocol), ``generalization`` (the zero-shot section), ``pipeline`` (collecting, training, evaluating, all cached;
``run_reproduce``), ``figures`` (the PNGs) and ``report``
(``RESULTS.md``).
"""

from policies.experiments.reproduce.figures import plot_comparison, plot_dthrl_vs_hac, plot_learning_curves, plot_robustness
from policies.experiments.reproduce.pipeline import ensure_dataset, run_reproduce, train_run
from policies.experiments.reproduce.plan import (
    BACKEND_LABEL,
    BASE_EXPERT_FRACTION,
    FRESH_BASE_SEED,
    SCENE_OFFSET,
    SHORT,
    SMALL_EVALUATION,
    TASK_ORDER,
    TUNE_BASE_SEED,
    VARIANT_ORDER,
    DataSpec,
    ResultsPlan,
    RunSpec,
    demo_path,
    find_report,
    plan_datasets,
    plan_evaluations,
    plan_runs,
    robustness_points,
    run_config,
)
from policies.experiments.reproduce.report import machine_description, software_description, write_markdown
from policies.experiments.reproduce.seeded import contenders, run_seeded_comparison

__all__ = [
    "BACKEND_LABEL", "BASE_EXPERT_FRACTION", "FRESH_BASE_SEED", "SCENE_OFFSET", "SHORT", "SMALL_EVALUATION", "TASK_ORDER", "TUNE_BASE_SEED",
    "VARIANT_ORDER", "DataSpec", "ResultsPlan", "RunSpec", "demo_path", "ensure_dataset", "find_report", "contenders",
    "machine_description", "plan_datasets", "plan_evaluations", "plan_runs",
    "plot_comparison", "plot_dthrl_vs_hac", "plot_learning_curves", "plot_robustness", "robustness_points", "run_config",
    "run_reproduce", "run_seeded_comparison", "software_description", "train_run", "write_markdown",
]
