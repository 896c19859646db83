"""Issue 51's long-horizon study as declared data: its settings, contenders (frozen on tuning scenes,
docs/records/long_horizon_freeze), training seeds, test sizes and scenes; every piece it needs (the
ManiSkill demonstrations at N = 3..6, each training run, each evaluation) as a record name and key;
its price from committed records; and the page's section (``rows``, ``render``).

One declaration serves two readers: ``scripts/price_long_horizon_study.py`` prints the price
(``report``), and ``dthrl reproduce`` serves each piece from the record store or lists it as pending
with its share of the same price (``study_rows``). Asked for by name (``--sections long-horizon``, not
store-only) it first makes what the store lacks (``StudyMaker``: the demonstrations, the frozen
contenders' runs and evaluations, the planners; not ``MAKING_MISSING``), each piece recorded as it ends.

Every cost comes from a committed record, never a typed number:

- CPU seconds per ManiSkill macro step, camera state, at N cubes (user + sys over executed macro
  steps): the `/usr/bin/time` lines of the expert's 100-episode held-out runs
  (docs/records/rearrange_expert_heldout/maniskill_n*_camera.txt, user only there) and of the
  recipe's ManiSkill probe (docs/records/rearrange_maniskill_probe/nN_time.txt over the macro
  steps of nN_steps.jsonl, start-up included); a least-squares line in N through them.
- Macro steps per episode: the planner's from its symbolic camera-state records at every N
  (docs/records/rearrange_learning_symbolic/expert_camera.jsonl); a learner's from the recipe's
  symbolic tuning records (success x its mean steps + failures at the macro-step limit), or, for
  contenders without such records (step-filtered BC, CQL, HAC online), every episode at the limit.
- Training: the user CPU seconds of each frozen contender's own training command at its frozen
  budget (sequences and distances included; ``FROZEN``'s run in docs/records/long_horizon_freeze,
  ``*_train_load.txt``); HAC online: its ManiSkill budget (``ResultsPlan``) of macro steps, each a
  ManiSkill step plus FROZEN's updates per step (``frozen_updates_per_step``) at the CPU seconds
  per update that its ManiSkill camera-state probe measured
  (docs/records/hac_objects_probe/maniskill_price.json).
- Demonstrations: the symbolic collection's macro steps per episode (the probe's collect record)
  at the ManiSkill step cost of the largest training size.

The target is issue 51's "about 30 h of compute on 2 cores": 60 CPU hours with both cores busy.
Cuts (secondary settings first, then HAC online to 5 seeds, as the issue allows) are applied in
order until the plan fits; the section declares the plan that fits.
"""

from __future__ import annotations

import json
import os
import re
from dataclasses import dataclass, field, replace

import numpy as np

from experiments.plan import ResultsPlan
from policies.core.rearrange import macro_step_limit
from policies.methods.hac import HACConfig

ROOT = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..")
RECORDS = os.path.join(ROOT, "docs", "records")
"""The committed records the price reads (not the record store: the study has none of its own yet)."""

TARGET_HOURS, CORES = 30.0, 2
SCENES = 100
"""Test scenes per (N, setting), the same for every seed and contender."""
TEST_BASE_SEED = 5_100_000
"""The test scenes: seeds TEST_BASE_SEED .. + SCENES - 1 at every N and setting, for every contender
and training seed (pairs are scene by scene). Apart from the freeze's tuning scenes
(``TUNING_SEEDS``), the demonstrations' seeds (from ``DEMO_SEED``), the expert's held-out runs (7000
on) and the stack/sort protocol's scenes (900000 on, 3000000 on)."""
TUNING_SEEDS = range(500_000, 500_100)
"""The scenes the design was frozen on (docs/records/long_horizon_freeze/design.json)."""
DEMO_SEED = 0
SEEDS = 10
TRAINING_SIZES = (3, 4, 5, 6)
TEST_SIZES = (3, 4, 5, 6, 8, 10)
"""In distribution (the 'within 1 point' check) and zero-shot at 8 and 10 (the primary comparisons)."""
ZERO_SHOT = (8, 10)
"""Where the primary comparisons are made."""
FIGURE_SIZES = (7, 9)
"""Only for the figure of success against N = 3..10."""
DEMO_EPISODES = 2000
"""ManiSkill demonstrations per setting with data of its own, N = 3..6 in turn: the symbolic dataset's size."""
LEARNERS = ("mtgc_dt", "memoryless_twin", "bc_step_filtered", "cql", "hac_online")
PLANNERS = ("planner_camera", "planner_true")

_SHARED = "--embed-dim 32 --set-layers 1 --heads 2 --reverse-relations --settled --action-mask"
_RECIPE = "--method mtgc_dt --architecture objects --pel-distance data --layers 2 --batch-size 16 --lr 2e-3 --warmup-steps 20"
FROZEN = {  # contender -> (its key in docs/records/long_horizon_freeze, its `dthrl train` flags)
    "mtgc_dt": ("mtgc_dt", f"{_RECIPE} {_SHARED} --steps 600"),
    "memoryless_twin": ("mtgc_dt_memoryless", f"{_RECIPE} --no-history {_SHARED} --steps 600"),
    "bc_step_filtered": ("bc_step_data", f"--method bc --network objects --step-filter --relabel --pel-distance data "
                                         f"--batch-size 335 {_SHARED} --steps 600"),
    "cql": ("cql", f"--method cql --network objects --batch-size 335 {_SHARED} --steps 1800"),
    "hac_online": ("hac_online", f"--method hac_online --network objects --backend maniskill --scene-sizes 3-6 "
                                 f"--env-steps 20000 {_SHARED} --updates-per-step 1"),
}
"""The frozen contenders (docs/baselines.md "Frozen on tuning scenes (issue 51)"): the shared 32-wide
set encoder, the action mask for all, 600 updates of 335 macro steps (1800 for CQL); HAC online acts
in ManiSkill for ``ResultsPlan.hac_maniskill_env_steps`` macro steps (20000), its updates per step
frozen in the symbolic backend (docs/records/long_horizon_freeze/hac_online_design.json). The
planners need no freeze."""
ONLINE = ("hac_online",)
"""The FROZEN contenders that learn by acting, from no dataset (priced from their ManiSkill probe)."""
MAKING_MISSING = ("learners trained on a dataset's true states (the true-state reference; the plan that fits "
                  "trains none there)")
"""What ``StudyMaker`` does not make (those pieces stay pending)."""


SIMULATOR_WAITS = {"maniskill": {"early_stop": False}, "robosuite": {"early_stop": False}}
"""Every evaluation in a simulator runs the primitives' full waits (`--no-early-stop`): the
demonstrations are recorded with them (a recording controller's default), so training and test see
one physics, and the price reads records made with them (the symbolic backend has no waits)."""


@dataclass(frozen=True)
class Setting:
    name: str
    primary: bool
    own_data: bool
    """Collects its own ManiSkill demonstrations and trains its own offline learners."""
    sizes: tuple
    learners: tuple
    seeds: int
    hac_seeds: int
    narrow_learners: tuple = ()
    """Learners tested only at the zero-shot sizes of the primary comparisons (``ZERO_SHOT``)."""
    slug: str = ""
    """Its part of every record name of the setting."""
    options: tuple = ()
    """(field, value) pairs of its record keys: the policy's state, the noise grade, the failure rate."""
    backend: str = "maniskill"
    """Where its demonstrations are collected and its evaluations run (the tests' tiny study: symbolic)."""
    scenes: int = SCENES
    demo_episodes: int = DEMO_EPISODES
    train_flags: str = ""
    """Appended to each offline frozen contender's flags (the tests' tiny budgets; the study: none)."""
    hac_train_flags: str = ""
    """Appended to HAC online's (the tests' tiny symbolic run; the study: none)."""

    def runs_of(self, contender: str) -> int:
        """Trained models to evaluate (a planner is one)."""
        return 1 if contender in PLANNERS else self.hac_seeds if contender == "hac_online" else self.seeds

    def sizes_of(self, contender: str) -> tuple:
        return tuple(n for n in self.sizes if n in ZERO_SHOT) if contender in self.narrow_learners else self.sizes


STUDY = (
    Setting("camera (physics)", True, True, TEST_SIZES + FIGURE_SIZES, LEARNERS, SEEDS, SEEDS, slug="camera",
            options=(("state", "camera"),)),
    Setting("high noise", False, True, TEST_SIZES, LEARNERS, SEEDS, SEEDS, slug="high_noise",
            options=(("state", "camera"), ("noise", "high"))),
    Setting("failure rate 0.2", False, True, TEST_SIZES, LEARNERS, SEEDS, SEEDS, slug="failures20",
            options=(("state", "camera"), ("failure_rate", 0.2))),
    Setting("true state (reference)", False, False, TEST_SIZES, LEARNERS, SEEDS, SEEDS, slug="true_state",
            options=(("state", "true"),)),
)


# ---- the pieces: record names and keys ----------------------------------------------------------

@dataclass
class Piece:
    """One record the study needs: its ``kind``, ``name`` and ``key`` in the record store, and its
    share of a price line (CPU s)."""

    kind: str
    name: str
    key: dict = field(compare=False)
    cpu_s: float = 0.0


def dataset_piece(setting: Setting) -> Piece:
    """The ManiSkill demonstrations a setting with data of its own trains on (the primary's otherwise)."""
    source = setting if setting.own_data else STUDY[0]
    key = {"task": "rearrange", "backend": source.backend, "num_cubes": list(TRAINING_SIZES), "episodes": source.demo_episodes,
           "seed": DEMO_SEED, **dict(o for o in source.options if o[0] != "state")}
    return Piece("dataset", f"long_horizon_{source.slug}_rearrange_n3-6", key)


def train_piece(setting: Setting, contender: str, seed: int) -> Piece:
    """A frozen contender's training run: FROZEN's flags and the setting's (tiny) ones; ``data``: the
    dataset piece it learns from (None: HAC online acts in the simulator)."""
    name = f"long_horizon_{setting.slug}_{contender}_s{seed}"
    tiny = setting.hac_train_flags if contender in ONLINE else setting.train_flags
    flags = " ".join((FROZEN[contender][1], tiny)).strip()
    data = None if contender in ONLINE else dataset_piece(setting).name
    return Piece("train", name, {"run": name, "flags": flags, "seed": seed, "data": data, **dict(setting.options)})


def eval_piece(setting: Setting, contender: str, seed: int, n: int) -> Piece:
    """An evaluation of a training run (or a planner: kind ``planner``, ``seed`` unused) at N = ``n``."""
    run = f"long_horizon_{setting.slug}_{contender}" + ("" if contender in PLANNERS else f"_s{seed}")
    key = {"run": run, "backend": setting.backend, "task": "rearrange", "num_cubes": n, "episodes": setting.scenes,
           "base_seed": TEST_BASE_SEED, **dict(setting.options), **SIMULATOR_WAITS.get(setting.backend, {})}
    if contender in PLANNERS:  # a planner reads the state its name says, whatever the setting's learners read
        key["state"] = contender.removeprefix("planner_")
    return Piece("planner" if contender in PLANNERS else "eval", f"{run}__{setting.backend}__rearrange__n{n}", key)


def scene_seeds(piece: Piece) -> range:
    """The simulator seeds of an evaluation piece's scenes."""
    return range(piece.key["base_seed"], piece.key["base_seed"] + piece.key["episodes"])


# ---- measured costs, read from the records ------------------------------------------------------

def _time_line(text: str) -> tuple:
    """The last '/usr/bin/time -f "%e %U %S"' line of a record (alone, or after 'LABEL: '):
    (wall, user, sys) seconds."""
    found = re.findall(r"^(?:.*: )?([\d.]+) ([\d.]+) ([\d.]+)\s*$", text, re.M)
    if not found:
        raise ValueError("no '/usr/bin/time' line of three numbers")
    return tuple(float(x) for x in found[-1])


def expert_step_points(records: str) -> list:
    """(N, CPU s per macro step, 'source') of the expert's held-out ManiSkill runs: user seconds
    over the primitive attempts (every attempt is one executed macro step)."""
    points = []
    for n in (8, 10):
        text = open(os.path.join(records, "rearrange_expert_heldout", f"maniskill_n{n}_camera.txt")).read()
        user = float(re.search(r"user ([\d.]+) s", text).group(1))
        attempts = sum(int(a) for a in re.findall(r"^\s+\w+\s+\d+ / (\d+)\s+none", text, re.M)[:4])
        points.append((n, user / attempts, f"expert N={n}: {user:.0f} s user / {attempts} macro steps"))
    return points


def _probe_run(folder: str, name: str) -> tuple:
    """(CPU s = user + sys, macro steps) of one probe command (its nN_time.txt and nN_steps.jsonl)."""
    _, user, sys_ = _time_line(open(os.path.join(folder, f"{name}_time.txt")).read())
    return user + sys_, sum(1 for line in open(os.path.join(folder, f"{name}_steps.jsonl")) if line.strip())


def probe_step_points(records: str) -> tuple:
    """The recipe's probe: (start-up CPU s of one `dthrl eval` command, [(N, CPU s per macro step,
    'source')]). The same N = 4 command for 10 episodes and for 1 (its first) tells the start-up
    from the steps; every other size's run (nN_time.txt) is priced net of that start-up."""
    folder = os.path.join(records, "rearrange_maniskill_probe")
    (cpu10, steps10), (cpu1, steps1) = _probe_run(folder, "n4"), _probe_run(folder, "n4_1ep")
    per_step4 = (cpu10 - cpu1) / (steps10 - steps1)
    startup = cpu1 - steps1 * per_step4
    points = [(4, per_step4, f"probe N=4: ({cpu10:.1f} - {cpu1:.1f}) s / ({steps10} - {steps1}) macro steps")]
    sizes = sorted(int(m.group(1)) for name in os.listdir(folder) if (m := re.fullmatch(r"n(\d+)_time\.txt", name)))
    for n in (n for n in sizes if n != 4):
        cpu, steps = _probe_run(folder, f"n{n}")
        points.append((n, (cpu - startup) / steps, f"probe N={n}: ({cpu:.1f} - {startup:.1f} start-up) s / {steps} macro steps"))
    return startup, points


@dataclass
class Costs:
    step_fit: tuple
    """(slope, intercept): CPU s per ManiSkill macro step = slope * N + intercept."""
    step_sources: list
    eval_startup_s: float
    """CPU s of one `dthrl eval` command's start-up (one per contender, seed, N and setting)."""
    planner_steps: dict
    """N -> the planner's mean macro steps per episode (camera state)."""
    learner_steps: dict
    """N -> the recipe's expected macro steps per episode (failures at the limit)."""
    train_s: dict
    """Contender -> CPU s of one training run at its frozen budget."""
    hac_update_s: float
    demo_steps_per_episode: float

    def step_cpu(self, n: int) -> float:
        slope, intercept = self.step_fit
        return slope * n + intercept


def read_costs(records: str) -> Costs:
    startup, probe_points = probe_step_points(records)
    points = expert_step_points(records) + probe_points
    slope, intercept = np.polyfit([p[0] for p in points], [p[1] for p in points], 1)
    planner = {}
    for line in open(os.path.join(records, "rearrange_learning_symbolic", "expert_camera.jsonl")):
        r = json.loads(line)
        planner[r["num_cubes"]] = r["mean_macro_steps"]
    learner = {}
    for n in TEST_SIZES:
        r = json.load(open(os.path.join(records, "rearrange_learning_symbolic_v2", f"maskrevsettled600_n{n}_greedy.json")))
        s = r["success_rate_mean"]
        learner[n] = s * (r["mean_macro_steps"] or 0.0) + (1 - s) * macro_step_limit(n)
    for n in FIGURE_SIZES:  # no record between the measured sizes: the larger neighbour's, per cube
        learner[n] = learner[n + 1] * n / (n + 1)
    probe = os.path.join(records, "rearrange_maniskill_probe")
    train_s = {c: frozen_training_cpu(records, c) for c in FROZEN if c not in ONLINE}
    hac = json.load(open(os.path.join(records, "hac_objects_probe", "maniskill_price.json")))
    collect = open(os.path.join(probe, "collect_symbolic.txt")).read()
    episodes, steps = re.search(r"(\d+) episodes, success.*?(\d+) macro steps", collect, re.S).groups()
    return Costs((float(slope), float(intercept)), [p[2] for p in points], startup, planner, learner, train_s,
                 hac["cpu_s_per_update"], int(steps) / int(episodes))


def frozen_training_cpu(records: str, contender: str) -> float:
    """User CPU s of ``contender``'s training command at its frozen budget and with the chosen rule
    (the action mask): the "N s wall, M s user" line of its freeze run's load record."""
    key, flags = FROZEN[contender]
    updates = re.search(r"--steps (\d+)", flags).group(1)
    text = open(os.path.join(records, "long_horizon_freeze", f"{key}_mask_u{updates}_s0_train_load.txt")).read()
    return float(re.search(r"([\d.]+) s wall, ([\d.]+) s user", text).group(2))


def frozen_updates_per_step() -> int:
    """HAC online's updates per macro step: FROZEN's flag, else its default."""
    found = re.search(r"--updates-per-step (\d+)", FROZEN["hac_online"][1])
    return int(found.group(1)) if found else HACConfig().updates_per_step


# ---- the price ----------------------------------------------------------------------------------

def episode_steps(costs: Costs, contender: str, n: int) -> float:
    if contender in PLANNERS:
        return costs.planner_steps[n]
    if contender in ("mtgc_dt", "memoryless_twin"):
        return costs.learner_steps[n]
    return float(macro_step_limit(n))  # no record of their ManiSkill-like success at every N: the upper bound


def _evaluations(s: Setting, costs: Costs, add) -> None:
    """A setting's evaluation lines: per contender its runs x scenes x sizes, then the commands' start-up."""
    commands = []
    for c in s.learners + PLANNERS:
        sizes = sorted(s.sizes_of(c))
        pieces = [replace(eval_piece(s, c, seed, n), cpu_s=SCENES * episode_steps(costs, c, n) * costs.step_cpu(n))
                  for seed in range(s.runs_of(c)) for n in sizes]
        add(s, f"evaluate {c}: {s.runs_of(c)} x {SCENES} scenes x N = {','.join(map(str, sizes))}", pieces)
        commands += [replace(p, cpu_s=costs.eval_startup_s) for p in pieces]
    add(s, f"start-up of {len(commands)} evaluation commands", commands)


def priced_lines(study: tuple, costs: Costs) -> list:
    """One dict per line of the price: setting, piece (what it is), count (the records it covers),
    unit CPU s, CPU hours, and ``pieces`` (each record's share)."""
    plan = ResultsPlan()
    lines = []

    def add(setting, piece, pieces):
        seconds = sum(p.cpu_s for p in pieces)
        lines.append({"setting": setting.name, "piece": piece, "count": len(pieces),
                      "unit_cpu_s": seconds / len(pieces), "cpu_hours": seconds / 3600, "pieces": pieces})

    largest = max(TRAINING_SIZES)
    train_s = costs.train_s
    for s in study:
        if s.own_data:
            add(s, f"ManiSkill demonstrations, N = 3..6, {DEMO_EPISODES} episodes",
                [replace(dataset_piece(s), cpu_s=DEMO_EPISODES * costs.demo_steps_per_episode * costs.step_cpu(largest))])
        data = "" if s.own_data else " on the primary data's true states"
        for c in (c for c in s.learners if c in train_s):
            add(s, f"train {c}{data} x {s.seeds} seeds",
                [replace(train_piece(s, c, seed), cpu_s=train_s[c]) for seed in range(s.seeds)])
        if "hac_online" in s.learners:
            env_steps = plan.hac_maniskill_env_steps
            per_step = costs.step_cpu(largest) + frozen_updates_per_step() * costs.hac_update_s
            curve = plan.hac_curve_points * plan.curve_episodes * macro_step_limit(largest) * costs.step_cpu(largest)
            add(s, f"HAC online in ManiSkill, {env_steps} macro steps + curve x {s.hac_seeds} seeds",
                [replace(train_piece(s, "hac_online", seed), cpu_s=env_steps * per_step + curve)
                 for seed in range(s.hac_seeds)])
        _evaluations(s, costs, add)
    return lines


def price_lines(study: tuple, costs: Costs) -> list:
    """``priced_lines`` without their pieces (what the price's JSON holds)."""
    return [{k: v for k, v in line.items() if k != "pieces"} for line in priced_lines(study, costs)]


def _secondary(study, change):
    return tuple(change(s) if not s.primary else s for s in study)


def _primary(study, change):
    return tuple(change(s) if s.primary else s for s in study)


def _only(learners):
    return lambda s: replace(s, learners=tuple(c for c in s.learners if c in learners))


CUTS = (  # in order: secondary settings first (issue 51), then what no primary comparison reads,
    # then HAC online to 5 seeds (the issue allows it), then the last secondary setting
    ("true-state reference: planners only (no learner trained on true states)",
     lambda st: tuple(replace(s, learners=()) if s.name.startswith("true state") else s for s in st)),
    ("secondary settings: test only at N = 8 and 10",
     lambda st: _secondary(st, lambda s: replace(s, sizes=tuple(n for n in s.sizes if n in ZERO_SHOT)))),
    ("secondary settings: no HAC online", lambda st: _secondary(st, _only(LEARNERS[:4]))),
    ("secondary settings: 5 training seeds",
     lambda st: _secondary(st, lambda s: replace(s, seeds=min(s.seeds, 5), hac_seeds=min(s.hac_seeds, 5)))),
    ("secondary settings: MTGC-DT and its twin only (and the planners)",
     lambda st: _secondary(st, _only(("mtgc_dt", "memoryless_twin")))),
    ("drop the failure-rate 0.2 setting", lambda st: tuple(s for s in st if s.name != "failure rate 0.2")),
    ("primary: BC, CQL and HAC online tested only at N = 8 and 10 (N = 3..7, 9: MTGC-DT, twin, planners)",
     lambda st: _primary(st, lambda s: replace(s, narrow_learners=("bc_step_filtered", "cql", "hac_online")))),
    ("primary: HAC online 5 seeds, then a secondary comparison (the issue allows it)",
     lambda st: _primary(st, lambda s: replace(s, hac_seeds=min(s.hac_seeds, 5)))),
    ("drop the high-noise setting", lambda st: tuple(s for s in st if s.name != "high noise")),
    ("primary: figure-only sizes N = 7, 9 out",
     lambda st: _primary(st, lambda s: replace(s, sizes=tuple(n for n in s.sizes if n not in FIGURE_SIZES)))),
)


def total(lines: list) -> float:
    return sum(line["cpu_hours"] for line in lines)


def cut_plan(study: tuple, costs: Costs, capacity: float) -> tuple:
    """Apply CUTS in order until the total fits: (the cuts taken, each with its total after, the
    final study)."""
    taken, lines = [], price_lines(study, costs)
    for name, cut in CUTS:
        if total(lines) <= capacity:
            break
        study = cut(study)
        lines = price_lines(study, costs)
        taken.append({"cut": name, "total_after_cpu_hours": total(lines)})
    return taken, study


def report(records: str = RECORDS) -> dict:
    costs = read_costs(records)
    capacity = TARGET_HOURS * CORES
    lines = price_lines(STUDY, costs)
    cuts, plan = cut_plan(STUDY, costs, capacity)
    plan_lines = price_lines(plan, costs)
    return {"target_hours": TARGET_HOURS, "cores": CORES, "capacity_cpu_hours": capacity,
            "step_cpu_s": {n: costs.step_cpu(n) for n in sorted(TEST_SIZES + FIGURE_SIZES)}, "step_sources": costs.step_sources,
            "eval_startup_s": costs.eval_startup_s,
            "lines": lines, "total_cpu_hours": total(lines), "cuts": cuts, "plan_lines": plan_lines,
            "plan_cpu_hours": total(plan_lines), "fits": total(plan_lines) <= capacity}
