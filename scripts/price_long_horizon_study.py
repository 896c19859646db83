"""The price of issue 51's long-horizon study: the declared protocol times measured costs.

The protocol (settings x contenders x training seeds x test sizes x scenes, the training runs,
HAC online in ManiSkill with its budget, the ManiSkill demonstrations at N = 3..6) is declared
below as data. Every cost comes from a committed record, never a typed number:

- CPU seconds per ManiSkill macro step, camera state, at N cubes (user + sys over executed macro
  steps): the `/usr/bin/time` lines of the expert's 100-episode held-out runs
  (docs/records/rearrange_expert_heldout/maniskill_n*_camera.txt, user only there) and of the
  recipe's ManiSkill probe (docs/records/rearrange_maniskill_probe/nN_time.txt over the macro
  steps of nN_steps.jsonl, start-up included); a least-squares line in N through them.
- Macro steps per episode: the planner's from its symbolic camera-state records at every N
  (docs/records/rearrange_learning_symbolic/expert_camera.jsonl); a learner's from the recipe's
  symbolic tuning records (success x its mean steps + failures at the macro-step limit), or, for
  contenders without such records (step-filtered BC, CQL, HAC online), every episode at the limit.
- Training: the probe's `/usr/bin/time` of the recipe (sequences included; the larger of its
  oracle-distance and data-distance runs) for MTGC-DT and its twin; the `seconds` of the
  contenders' symbolic training summaries for BC and CQL (wall at one thread, so at least their
  CPU); HAC online: its ManiSkill budget (``ResultsPlan``) of macro
  steps, each a ManiSkill step plus ``HACConfig.updates_per_step`` updates priced at CQL's update.
- Demonstrations: the symbolic collection's macro steps per episode (the probe's collect record)
  at the ManiSkill step cost of the largest training size.

    python scripts/price_long_horizon_study.py [--json] [--records DIR]

The target is issue 51's "about 30 h of compute on 2 cores": 60 CPU hours with both cores busy.
Cuts (secondary settings first, then HAC online to 5 seeds, as the issue allows) are applied in
order until the plan fits.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import sys
from dataclasses import dataclass, replace

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))  # experiments/ is not installed
from experiments.plan import ResultsPlan  # noqa: E402
from policies.core.rearrange import macro_step_limit  # noqa: E402
from policies.methods.hac import HACConfig  # noqa: E402

ROOT = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..")
TARGET_HOURS, CORES = 30.0, 2
SCENES = 100
"""Test scenes per (N, setting), the same for every seed and contender."""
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

    def runs_of(self, contender: str) -> int:
        """Trained models to evaluate (a planner is one)."""
        return 1 if contender in PLANNERS else self.hac_seeds if contender == "hac_online" else self.seeds

    def sizes_of(self, contender: str) -> tuple:
        return tuple(n for n in self.sizes if n in ZERO_SHOT) if contender in self.narrow_learners else self.sizes


STUDY = (
    Setting("camera (physics)", True, True, TEST_SIZES + FIGURE_SIZES, LEARNERS, SEEDS, SEEDS),
    Setting("high noise", False, True, TEST_SIZES, LEARNERS, SEEDS, SEEDS),
    Setting("failure rate 0.2", False, True, TEST_SIZES, LEARNERS, SEEDS, SEEDS),
    Setting("true state (reference)", False, False, TEST_SIZES, LEARNERS, SEEDS, SEEDS),
)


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
    train_recipe_s: float
    train_bc_s: float
    train_cql_s: float
    cql_update_s: float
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
    recipe_cpu = []  # the oracle PEL distance and the study's data distance: the larger
    for name in ("train_load.txt", "train_data_load.txt"):
        _, user, sys_ = _time_line(open(os.path.join(probe, name)).read())
        recipe_cpu.append(user + sys_)
    contenders = os.path.join(records, "rearrange_contenders_symbolic")
    bc = json.load(open(os.path.join(contenders, "bc_step_data_s0_train.json")))
    cql = json.load(open(os.path.join(contenders, "cql_s0_train.json")))
    collect = open(os.path.join(probe, "collect_symbolic.txt")).read()
    episodes, steps = re.search(r"(\d+) episodes, success.*?(\d+) macro steps", collect, re.S).groups()
    return Costs((float(slope), float(intercept)), [p[2] for p in points], startup, planner, learner, max(recipe_cpu),
                 bc["seconds"], cql["seconds"], cql["seconds"] / cql["updates"], int(steps) / int(episodes))


# ---- the price ----------------------------------------------------------------------------------

def episode_steps(costs: Costs, contender: str, n: int) -> float:
    if contender in PLANNERS:
        return costs.planner_steps[n]
    if contender in ("mtgc_dt", "memoryless_twin"):
        return costs.learner_steps[n]
    return float(macro_step_limit(n))  # no record of their ManiSkill-like success at every N: the upper bound


def price_lines(study: tuple, costs: Costs) -> list:
    """One dict per piece: setting, piece, count (what is multiplied), unit CPU s, CPU hours."""
    plan, hac = ResultsPlan(), HACConfig()
    lines = []

    def add(setting, piece, count, unit_s):
        lines.append({"setting": setting.name, "piece": piece, "count": count, "unit_cpu_s": unit_s,
                      "cpu_hours": count * unit_s / 3600})

    largest = max(TRAINING_SIZES)
    train_s = {"mtgc_dt": costs.train_recipe_s, "memoryless_twin": costs.train_recipe_s,
               "bc_step_filtered": costs.train_bc_s, "cql": costs.train_cql_s}
    for s in study:
        if s.own_data:
            add(s, f"ManiSkill demonstrations, N = 3..6, {DEMO_EPISODES} episodes",
                DEMO_EPISODES, costs.demo_steps_per_episode * costs.step_cpu(largest))
        data = "" if s.own_data else " on the primary data's true states"
        for c in (c for c in s.learners if c in train_s):
            add(s, f"train {c}{data} x {s.seeds} seeds", s.seeds, train_s[c])
        if "hac_online" in s.learners:
            env_steps = plan.hac_maniskill_env_steps
            per_step = costs.step_cpu(largest) + hac.updates_per_step * costs.cql_update_s
            curve = plan.hac_curve_points * plan.curve_episodes * macro_step_limit(largest) * costs.step_cpu(largest)
            add(s, f"HAC online in ManiSkill, {env_steps} macro steps + curve x {s.hac_seeds} seeds",
                s.hac_seeds, env_steps * per_step + curve)
        for c in s.learners + PLANNERS:
            runs = s.runs_of(c)
            sizes = sorted(s.sizes_of(c))
            unit = sum(episode_steps(costs, c, n) * costs.step_cpu(n) for n in sizes)
            add(s, f"evaluate {c}: {runs} x {SCENES} scenes x N = {','.join(map(str, sizes))}", runs * SCENES, unit)
        commands = sum(s.runs_of(c) * len(s.sizes_of(c)) for c in s.learners + PLANNERS)
        add(s, f"start-up of {commands} evaluation commands", commands, costs.eval_startup_s)
    return lines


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
    final study's lines)."""
    taken, lines = [], price_lines(study, costs)
    for name, cut in CUTS:
        if total(lines) <= capacity:
            break
        study = cut(study)
        lines = price_lines(study, costs)
        taken.append({"cut": name, "total_after_cpu_hours": total(lines)})
    return taken, lines


def report(records: str) -> dict:
    costs = read_costs(records)
    capacity = TARGET_HOURS * CORES
    lines = price_lines(STUDY, costs)
    cuts, plan_lines = cut_plan(STUDY, costs, capacity)
    return {"target_hours": TARGET_HOURS, "cores": CORES, "capacity_cpu_hours": capacity,
            "step_cpu_s": {n: costs.step_cpu(n) for n in sorted(TEST_SIZES + FIGURE_SIZES)}, "step_sources": costs.step_sources,
            "eval_startup_s": costs.eval_startup_s,
            "lines": lines, "total_cpu_hours": total(lines), "cuts": cuts, "plan_lines": plan_lines,
            "plan_cpu_hours": total(plan_lines), "fits": total(plan_lines) <= capacity}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--records", default=os.path.join(ROOT, "docs", "records"))
    p.add_argument("--json", action="store_true")
    args = p.parse_args(argv)
    r = report(args.records)
    if args.json:
        print(json.dumps(r))
        return 0
    print("CPU s per ManiSkill macro step (camera state), a line in N through:")
    for source in r["step_sources"]:
        print(f"  {source}")
    print("  the line: " + ", ".join(f"N={n} {s:.3f}" for n, s in r["step_cpu_s"].items()))
    print(f"  start-up of one evaluation command: {r['eval_startup_s']:.1f} s")
    print(f"{'setting':<24} {'piece':<78} {'CPU h':>7}")
    for line in r["lines"]:
        print(f"{line['setting']:<24} {line['piece']:<78} {line['cpu_hours']:7.2f}")
    print(f"total {r['total_cpu_hours']:.1f} CPU h against {r['capacity_cpu_hours']:.0f} "
          f"({r['target_hours']:.0f} h on {r['cores']} cores)")
    print("proposed cuts, in order, until it fits:")
    for cut in r["cuts"]:
        print(f"  - {cut['cut']}: {cut['total_after_cpu_hours']:.1f} CPU h after")
    by_setting: dict = {}
    for line in r["plan_lines"]:
        by_setting[line["setting"]] = by_setting.get(line["setting"], 0.0) + line["cpu_hours"]
    print(f"plan: {r['plan_cpu_hours']:.1f} CPU h, {'fits' if r['fits'] else 'does NOT fit'} ("
          + "; ".join(f"{name} {hours:.1f}" for name, hours in by_setting.items()) + ")")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
