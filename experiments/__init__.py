"""``dthrl reproduce``: the paper's experiments and ours on this project's data and primitives, one
generated page, ``docs/RESULTS.md``, with PNG figures.

    dthrl reproduce                 # full size (make reproduce): every piece not yet in results/records
    dthrl reproduce --store-only    # the page from the committed records alone; what they lack is listed as pending
    dthrl reproduce --quick         # smoke-run sizes, into runs/results_quick (make reproduce-quick)
    dthrl reproduce --sections generalization --out runs/results/GEN.md   # some sections, one page of its own

The page is a list of declared sections (``pipeline.SECTION_DECLARATIONS``: the main comparison and
its contenders, ``seeded.CONTENDERS``; learning curves; across simulators; the settings with headroom,
``plan.headroom_settings``; deployment; generalization; HAC online; issue 51's long-horizon study,
``long_horizon``), each a function from the plan (``plan.ResultsPlan``) to rows, a choice rule and a
renderer. Every piece a row needs (a dataset, a
training run, an evaluation, the planner) is a record in ``results/records``, served from there by the
one scheduler (``scheduler``) or made (``making``), so a rerun, an interrupted run or a fresh clone only
does what is missing; then the peer benchmark, ``RESULTS.md`` (``report``), its figures and the quoted
blocks of README and docs (``blocks``).
"""

from experiments.making import ensure_dataset, train_run
from experiments.pipeline import run_reproduce
from experiments.plan import DataSpec, ResultsPlan, RunSpec, demo_path, run_config
from experiments.seeded import contenders

__all__ = ["DataSpec", "ResultsPlan", "RunSpec", "contenders", "demo_path", "ensure_dataset", "run_config",
           "run_reproduce", "train_run"]
