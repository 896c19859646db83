"""What ``dthrl reproduce`` runs: its sizes (``ResultsPlan``), datasets (``DataSpec``), training runs
(``RunSpec``) and each method's budget (``TRAINING``). Pure bookkeeping: nothing here trains,
evaluates or starts a simulator."""

from __future__ import annotations

import os
from dataclasses import asdict, dataclass, replace
from typing import Callable, Optional

from experiments.settings import (
    FRESH,
    HELD_OUT,
    PERCEPTION_LEVELS,
    EvalSetting,
)
from policies.core.executor import Executor
from policies.methods import get_method
from policies.primitives.perception import SENSOR_NOISE

TASK_ORDER = ("stack", "sort")
BACKEND_LABEL = {"maniskill": "ManiSkill", "robosuite": "robosuite"}
BASE_EXPERT_FRACTION = 0.05
SMALL_EVALUATION = 10
"""Evaluations of at most this many episodes run in the calling process (``ResultsPlan.fan_out``)."""
FAILURE_RATES = (0.1, 0.3)
"""The stochastic-primitive settings: grasps and placements fail at these rates (``dthrl collect
--failure-rate``), in the data and in the evaluation alike."""
LOW_DATA = (20, 50)
"""The low-data settings: the first this many episodes per task of the base dataset."""
TRAINED_SIZES = (3, 4)
"""The generalization section's training mixture: scenes of these many cubes, both tasks."""
GENERALIZATION_SIZES = {"stack": (3, 4, 5, 6), "sort": (3, 4, 5)}
"""Where the generalization section evaluates each task (every size its scenes allow)."""
CROSS_SIMULATOR_SIZE = 5
"""The generalization section's robosuite row: this size, zero-shot across simulators too."""
SKIP_REFUSED_LABEL = "refused actions skipped"
"""How a row acting with ``SkipRefused``'s rule is labelled."""


def size_setting(num_cubes: int, tuning: bool = False, skip_refused: bool = False) -> str:
    """The name of the evaluation setting of ``num_cubes``-cube scenes (tuning episodes, ``SkipRefused``)."""
    return EvalSetting("tune" if tuning else "fresh", num_cubes, decoding="skip_refused" if skip_refused else "greedy").name


@dataclass
class ResultsPlan:
    """Sizes of one reproduce run (``--quick`` shrinks them for a smoke run)."""

    steps: int = 3000
    """MTGC-DT training steps."""
    eval_every: int = 500
    curve_episodes: int = 10
    """Learning curves: ManiSkill episodes per task at each point (the tuning seeds)."""
    bc_steps: int = 3000
    hac_updates: int = 5000
    hac_env_steps: int = 100_000
    """HAC online's environment macro steps where it trains in the symbolic backend (its tuning and its
    symbolic-trained rows): there its curve was still rising at 60000 (docs/baselines.md); `--hac-env-steps N`."""
    hac_maniskill_env_steps: Optional[int] = 20_000
    """HAC online's budget in ManiSkill (None: ``hac_env_steps``): about 36 times the 5,626 macro steps of
    the offline rows' 400 logged episodes; RESULTS.md's HAC online table says what each seed took and
    whether its curve reached its plateau."""
    hac_curve_points: int = 10
    hac_online_seeds: int = 5
    """HAC online's training seeds in ManiSkill; its symbolic-trained rows take ``training_seeds``."""
    hac_online_rows: tuple = ("hac_online_symbolic", "hac_online_demos_symbolic", "hac_online", "hac_online_demos")
    """``seeded.HAC_ONLINE_ROWS`` that run, the cheap symbolic-trained ones first."""
    hac_actors: int = 2
    demo_episodes: int = 200
    data_dir: Optional[str] = "runs"
    """Demonstrations in DATA_DIR/demos, datasets in DATA_DIR/datasets (None: inside the runs folder)."""
    training_seeds: int = 5
    """Main comparison: every contender trained with seeds 0 .. training_seeds - 1."""
    seeded_eval_seeds: int = 10
    seeded_eval_episodes: int = 5
    """Per training seed and task, seeded_eval_seeds x seeded_eval_episodes fresh episodes on scenes of
    its own (``SCENE_OFFSET``), in every section."""
    seeded_tune_episodes: int = 50
    """Main comparison: tuning episodes per task and candidate (symbolic backend, tuning seeds)."""
    workers: Optional[int] = 2
    """Simulator processes, or Ray tasks in flight (None with Ray: every CPU of the cluster)."""
    train_processes: int = 2
    """Training runs side by side, each with an equal share of the cores' torch threads."""
    executor: str = "local"
    address: Optional[str] = None
    """Where collections and evaluations run (``policies.core.executor.Executor``)."""
    generalization_seeds: int = 5
    generalization_rows: tuple = ("objects", "objects_no_history", "objects_relative", "objects_no_previous_action",
                                  "objects_no_previous_action_skip_refused")
    """``generalization.ROWS`` that run; the fixed model and the planner come along."""
    generalization_held_out: bool = True
    """The first row also trained without the held-out 3-cube goals and evaluated on them."""
    generalization_zero_shot: bool = True
    """False: only the held-out-goal row."""
    embed_dim: Optional[int] = None
    """None: the default widths (the tests set a tiny one for every network)."""

    def fan_out(self, jobs: Optional[int] = None) -> Executor:
        """The executor for ``jobs`` episodes (None: a collection): this process for a handful (a
        worker's simulator costs more to start than it saves), else the plan's."""
        if jobs is not None and jobs <= SMALL_EVALUATION:
            return Executor()
        return Executor(self.executor, self.workers, self.address)

    @classmethod
    def quick(cls) -> "ResultsPlan":
        return cls(steps=300, eval_every=100, curve_episodes=3, bc_steps=300, hac_updates=500, hac_env_steps=200,
                   hac_maniskill_env_steps=None, hac_curve_points=2, hac_online_seeds=1,
                   demo_episodes=30, training_seeds=2, seeded_eval_seeds=2, seeded_eval_episodes=1,
                   seeded_tune_episodes=10, data_dir=None, headroom_seeds=1,
                   headroom=("held_out_goals", "failures30", "data20", "no_expert"),
                   headroom_contenders=("goal_pel", "mlp_pel", "bc_relabel", "hac_offline"),
                   curve_contenders=("goal_pel", "bc_relabel"), deployment_contenders=("goal_pel",),
                   generalization_seeds=1, generalization_rows=("objects",),
                   generalization_held_out=False)

    headroom_seeds: int = 5
    """Headroom settings: every contender's chosen candidate trained with seeds 0 .. headroom_seeds - 1."""
    headroom: tuple = ("held_out_goals", "failures10", "failures30", "data20", "no_expert", "perception_low",
                       "perception_high")
    """Which settings with headroom run (``headroom_settings``' keys; data50 exists too)."""
    headroom_contenders: Optional[tuple] = ("goal_pel", "mlp_pel", "step_filtered_bc", "bc_relabel", "hac_offline")
    """Which contenders run in them (None: all): ours and the strongest of each family, since a setting
    costs about an hour per MTGC-DT contender on 2 cores."""
    failure_aware: tuple = ("goal_pel", "goal_pel_norm", "mlp_pel", "step_filtered_bc")
    """In the settings with failing primitives, these contenders also run with each of
    ``failure_rules``, beside the paper's rule: does PEL lose there because it charges the right
    action for a missed grasp?"""
    failure_rules: tuple = ("intended", "free")
    """The failure-aware detours (``policies.data.sequences.PEL_FAILURES``); row keys get ``_<rule>``."""
    deployment: Optional[str] = "failures30"
    """The failing-primitives setting (a ``headroom_settings`` key) the shipped default is chosen for
    (``seeded.run_deployment``; None: no deployment section): a user's real primitives fail sometimes."""
    deployment_contenders: tuple = ("goal_pel", "goal_pel_norm")
    """The candidates for the shipped default (``seeded.run_deployment``)."""
    deployment_rule: str = "intended"
    failure_trained: Optional[str] = "failures30"
    """The failing-primitives setting (a ``headroom_settings`` key) whose data, joined with the base
    data, the evaluation-only settings' failure-trained rows learn from (None: no such rows)."""
    failure_trained_contenders: tuple = ("goal_pel_norm", "mlp_pel", "step_filtered_bc")
    """In the evaluation-only settings (noisy perception), these also run trained on the base data and
    ``failure_trained``'s: a cube a wrong reading puts down astray leaves a state like a failed
    primitive's; does having learned to recover from those help?"""
    skip_refused_contenders: tuple = ("goal_pel_norm", "mlp_pel", "step_filtered_bc")
    """Every contender alike acting with ``SkipRefused``'s decoding rule too (row key +
    ``_skip_refused``; the same runs): is the rule's gain ours alone?"""
    deployment_skip_refused: bool = True
    """The deployment section's chosen row also acts with the rule, a candidate under the same test."""
    curve_contenders: tuple = ("goal_pel", "mlp_pel", "bc_relabel", "hac_offline")
    """Contenders trained again with every training seed and a learning curve (``curve_episodes``
    tuning episodes per task in ManiSkill every ``eval_every`` steps)."""

    def eval_size(self, setting, training_seed: int = 0) -> tuple[int, int, int]:
        """(seeds, episodes per seed, first seed) of an evaluation setting for a run of ``training_seed``."""
        return EvalSetting.parse(setting).size(self.seeded_eval_seeds, self.seeded_eval_episodes, self.seeded_tune_episodes,
                                               training_seed)


# ---- data ----------------------------------------------------------------------------------------

@dataclass(frozen=True)
class DataSpec:
    """One training dataset: both tasks' demonstrations in ``backend`` with this mix, or the subset of
    dataset ``source`` (the first ``per_task`` episodes per task, the goals of split ``goals``), or the
    ``union`` of other datasets; ``sizes``: scenes' cube counts (several: the object-centric layout)."""

    name: str
    backend: str
    expert_fraction: float = BASE_EXPERT_FRACTION
    noise: float = 0.0
    failure_rate: float = 0.0
    source: str = ""
    per_task: Optional[int] = None
    goals: Optional[str] = None
    sizes: tuple = (3,)
    union: tuple = ()

    def __post_init__(self):
        mixed = (self.expert_fraction, self.noise, self.failure_rate, self.source) != (BASE_EXPERT_FRACTION, 0.0, 0.0, "")
        if self.sizes != (3,) and mixed:
            raise ValueError(f"{self.name}: scenes of other sizes come only in the base mix")
        if self.union and (mixed or self.sizes != (3,)):
            raise ValueError(f"{self.name}: a union takes its members' mixes, none of its own")

    def key(self) -> dict:
        """The spec as a record key, ``union`` only where set (a key written before the field existed is the same)."""
        fields = asdict(self)
        if not self.union:
            del fields["union"]
        return fields

    @property
    def layout(self) -> Optional[str]:
        return None if self.sizes == (3,) else "objects"

    @property
    def label(self) -> str:
        return self.name[len(self.backend) + 1:]


def _pct(x: float) -> str:
    return f"{round(100 * x):02d}"


@dataclass(frozen=True)
class Headroom:
    """One setting with headroom: every contender trained on ``data`` (``retrain`` False: the main
    comparison's runs), evaluated at ``evaluation``."""

    key: str
    title: str
    what: str
    data: DataSpec
    evaluation: EvalSetting = FRESH
    retrain: bool = True


def headroom_settings(plan: ResultsPlan) -> list[Headroom]:
    """The settings with headroom ``plan.headroom`` names, in the page's order."""
    out = [Headroom("held_out_goals", "Held-out goals",
                    "trained without 2 of the 6 stacking orders and a third of the sorting goals; evaluated only on those",
                    DataSpec("maniskill_seen_goals", "maniskill", source="maniskill", goals="seen"), HELD_OUT)]
    for rate in FAILURE_RATES:
        out.append(Headroom(f"failures{_pct(rate)}", f"Stochastic primitives ({rate:.0%})",
                            f"every grasp and placement fails at {rate:.0%} (a missed grasp; the cube put down on the table), "
                            "in the data and in the evaluation",
                            DataSpec(f"maniskill_failures{_pct(rate)}", "maniskill", failure_rate=rate),
                            EvalSetting(failure_rate=rate)))
    for n in LOW_DATA:
        if n < plan.demo_episodes:
            out.append(Headroom(f"data{n}", f"Low data ({n} episodes per task)",
                                f"the first {n} episodes per task of the base dataset",
                                DataSpec(f"maniskill_data{n}", "maniskill", source="maniskill", per_task=n)))
    for level, mode in PERCEPTION_LEVELS.items():
        noise = SENSOR_NOISE[mode]
        out.append(Headroom(f"perception_{level}", f"Noisy perception ({level})",
                            f"the primitives find their targets with the RGB-D cameras through a {level}-grade sensor "
                            f"({1000 * noise.depth_std:g} mm depth noise, {noise.dropout:.0%} dropped pixels, "
                            f"{1000 * noise.pose_std:g} mm calibration error per axis"
                            + (f", two cubes' labels swapped in {noise.wrong_segment:.0%} of frames" if noise.wrong_segment
                               else "") + "); nothing trained for it: the main comparison's checkpoints (the base data) "
                            "and, where named so, those trained for failing primitives (the shipped default's configuration and the others "
                            "on the same data)",
                            DataSpec("maniskill", "maniskill"), EvalSetting(perception=level), retrain=False))
    out.append(Headroom("no_expert", "No expert episodes (0 %)", "the base mix without its expert share: 25 % "
                        "expert with detours, 75 % random exploration",
                        DataSpec("maniskill_expert00", "maniskill", expert_fraction=0.0)))
    return [h for h in out if h.key in plan.headroom]


def setting_named(plan: ResultsPlan, key: Optional[str]) -> Optional[Headroom]:
    """The setting with headroom ``key`` under ``plan``'s sizes, whether or not the plan runs it."""
    return next(iter(headroom_settings(replace(plan, headroom=(key,))))) if key else None


def failure_trained_setting(plan: ResultsPlan) -> Optional[Headroom]:
    """The failing-primitives setting whose data the evaluation-only settings' failure-trained rows
    learn from; None where no such row runs."""
    if not plan.failure_trained_contenders or all(h.retrain for h in headroom_settings(plan)):
        return None
    return setting_named(plan, plan.failure_trained)


def with_base(setting: Headroom) -> DataSpec:
    return DataSpec(f"maniskill_with_{setting.key}", "maniskill", union=("maniskill", setting.data.name))


def demo_path(spec: DataSpec, task: str, data_dir: str, num_cubes: int = 3) -> str:
    """Where ``spec``'s demonstrations of ``task`` at ``num_cubes`` lie."""
    from demos.native import NATIVE_SUFFIX

    suffix = NATIVE_SUFFIX[spec.backend]
    if num_cubes != 3:
        return os.path.join(data_dir, "demos", f"n{num_cubes}", f"{task}_{spec.backend}_n{num_cubes}{suffix}")
    if not spec.label or spec.sizes != (3,):  # the files of make demos / make demos-robosuite
        return os.path.join(data_dir, "demos", f"{task}_{spec.backend}{suffix}")
    return os.path.join(data_dir, "demos", "robustness", f"{task}_{spec.backend}_{spec.label}{suffix}")


@dataclass(frozen=True)
class Row:
    """A row of a table of the page: its key in the results, its label, its information column (what it
    learns from beyond the data's states, actions, success and length). ``seeded.Contender``,
    ``seeded.HeadroomRow`` and ``generalization.GeneralizationRow`` add how the row is made."""

    key: str
    label: str
    information: str


# ---- runs ----------------------------------------------------------------------------------------

@dataclass(frozen=True)
class RunSpec:
    """One training run: ``method`` on dataset ``dataset`` ('' for HAC online), ``overrides`` over the
    method's config ((field, value) pairs; ``steps_scale`` scales the plan's steps); ``train_backend``:
    where an online method acts while training ('' its default, ManiSkill)."""

    name: str
    dataset: str
    method: str = "mtgc_dt"
    variant: str = "goal_pel"
    curve: bool = False
    overrides: tuple = ()
    train_backend: str = ""

    @property
    def backend(self) -> str:
        return "robosuite" if self.dataset.startswith("robosuite") else "maniskill"


HAC_ONLINE_ALTERNATIVE = (("updates_per_step", 4),)
"""HAC online's second tuning candidate: twice the update ratio."""
SHORT = (("steps_scale", 1 / 3),)
"""A tuning alternative of the imitation methods: a third of the training steps (early stopping)."""


@dataclass(frozen=True)
class Training:
    """How a plan sizes one method's runs: ``budget(plan, spec, scale)`` gives the config fields it
    sets (training length, learning-curve rate); ``units`` names the config field that measures a
    run (the compute estimate prices runs per unit); ``online``: it acts while it trains, so its cost
    is its simulator's and, outside the symbolic backend, its actors fill the cores alone."""

    units: str = "steps"
    budget: Callable[[ResultsPlan, RunSpec, float], dict] = lambda plan, spec, scale: {}
    online: bool = False


def _curve(spec: RunSpec, every: int) -> int:
    return every if spec.curve else 0


def _hac_online_budget(plan: ResultsPlan, spec: RunSpec, scale: float) -> dict:
    env_steps = plan.hac_env_steps if spec.train_backend == "symbolic" else plan.hac_maniskill_env_steps or plan.hac_env_steps
    return {"updates": plan.hac_updates, "env_steps": env_steps, "actors": plan.hac_actors,
            "learning_starts": min(get_method("hac_online").config().learning_starts, max(1, env_steps // 4)),
            "eval_every": _curve(spec, max(1, env_steps // plan.hac_curve_points))}


TRAINING = {
    "mtgc_dt": Training("steps", lambda plan, spec, scale: {
        "variant": spec.variant, "steps": max(1, round(plan.steps * scale)), "eval_every": _curve(spec, plan.eval_every),
        "checkpoint_every": max(round(plan.steps * scale) // 3, 1)}),
    "bc": Training("steps", lambda plan, spec, scale: {"steps": max(1, round(plan.bc_steps * scale)),
                                                        "eval_every": _curve(spec, plan.eval_every)}),
    # the online-only fields keep their defaults (a budget change retrains nothing offline)
    "hac_offline": Training("updates", lambda plan, spec, scale: {
        "updates": plan.hac_updates, "eval_every": _curve(spec, max(1, plan.hac_updates // 5))}),
    "hac_online": Training("env_steps", _hac_online_budget, online=True),
}
"""Each method's training declaration; a method not listed (another package's) trains with its
defaults and is measured in steps."""


def training(method: str) -> Training:
    return TRAINING.get(method, Training())


def acts_in_a_simulator(spec: RunSpec) -> bool:
    """Whether ``spec`` acts in a simulator while it trains: its actors fill the cores by themselves."""
    return training(spec.method).online and spec.train_backend != "symbolic"


def run_config(spec: RunSpec, plan: ResultsPlan):
    """The method's config for ``spec``: its defaults, the plan's budget (``TRAINING``), the overrides."""
    method = get_method(spec.method)
    over = dict(spec.overrides)
    scale = over.pop("steps_scale", 1.0)
    cfg = method.config(**{**training(spec.method).budget(plan, spec, scale), **over})
    if plan.embed_dim is not None:  # tiny networks for the tests
        for name, value in (("embed_dim", plan.embed_dim), ("heads", 2), ("hidden", plan.embed_dim)):
            if hasattr(cfg, name):
                setattr(cfg, name, value)
    return cfg


# ---- reading the results back (the figures and the tables share these) ---------------------------

def find_report(results: dict, run: str, task: str, setting: str, backend: str = "maniskill") -> Optional[dict]:
    """The report of ``run`` on ``task`` in ``backend`` at ``setting``; None when not evaluated."""
    return next((e["report"] for e in results["evaluations"]
                 if (e["run"], e["backend"], e["task"], e["setting"]) == (run, backend, task, setting)), None)


SECTIONS = ("main comparison", "learning curves", "across simulators", "settings with headroom", "deployment",
            "generalization", "HAC online", "long horizon", "datasets")
"""The page's sections in the order they are collected (``pipeline.SECTION_DECLARATIONS``; compute is counted per section)."""
