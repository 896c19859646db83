"""What ``run_policy_episode`` counts from the steps' ``info``: success only on the task's own
success (the rearrangement family also terminates on a lost cube), executed primitives that
failed (physical or injected, not refused ones), disturbed steps, and the recovery rate."""

from __future__ import annotations

from policies.evaluation.metrics import summarize_runs
from policies.evaluation.runner import run_policy_episode


class _ScriptedEnv:
    """Replays step infos: each item (duration, primitive_success, injected, disturbed, success, fail)."""

    def __init__(self, steps):
        self.steps = list(steps)

    def reset(self, seed=None):
        self.k = 0
        return 0, {"optimal_plan_length": 2}

    def step(self, action):
        duration, ok, injected, disturbed, success, fail = self.steps[self.k]
        self.k += 1
        info = {"duration": duration, "primitive_success": ok, "injected": injected,
                "disturbed": (1,) if disturbed else (), "success": success, "fail": fail}
        return 0, float(success), success or fail, self.k == len(self.steps) and not (success or fail), info


class _Policy:
    def reset(self):
        pass

    def act(self, obs):
        return 0


def test_a_lost_cube_ends_the_episode_as_a_failure():
    env = _ScriptedEnv([(50, True, False, False, False, False), (40, False, False, True, False, True)])
    o = run_policy_episode(env, _Policy(), seed=3)
    assert not o.success and o.macro_steps == 2 and o.failed_primitives == 1 and o.disturbed_steps == 1
    assert o.hidden_misplaced == 0  # an env that does not say: none


def test_the_episode_keeps_the_hidden_misplaced_cubes_of_its_last_step():
    env = _ScriptedEnv([(50, True, False, False, False, False), (40, True, False, False, False, False)])
    hidden = iter([2, 1])
    step = env.step
    env.step = lambda action: (lambda out: (*out[:4], {**out[4], "hidden_misplaced": next(hidden)}))(step(action))
    assert run_policy_episode(env, _Policy(), seed=3).hidden_misplaced == 1


def test_failed_primitives_count_executed_and_injected_ones_not_refusals():
    env = _ScriptedEnv([(0, False, False, False, False, False),   # refused: not a failed primitive
                        (30, False, True, False, False, False),   # injected failure
                        (60, False, False, False, False, False),  # physical failure
                        (60, True, False, False, True, False)])
    o = run_policy_episode(env, _Policy(), seed=1)
    assert o.success and o.inapplicable_steps == 1 and o.failed_primitives == 2 and o.injected_failures == 1


def test_recovery_rate_is_the_success_share_of_episodes_with_a_failed_primitive():
    recovered = run_policy_episode(_ScriptedEnv([(30, False, True, False, False, False),
                                                 (60, True, False, False, True, False)]), _Policy(), 0)
    lost = run_policy_episode(_ScriptedEnv([(30, False, False, False, False, True)]), _Policy(), 1)
    clean = run_policy_episode(_ScriptedEnv([(60, True, False, False, True, False)]), _Policy(), 2)
    report = summarize_runs("rearrange", "symbolic", [[recovered, lost, clean]], seconds=1.0)
    assert report.recovery_rate == 0.5 and report.failed_primitives == 2 and report.injected_failures == 1
    assert report.success_rate_mean == 2 / 3
    assert summarize_runs("rearrange", "symbolic", [[clean]], 1.0).recovery_rate is None
