"""The object-centric MTGC-DT (``policies.models.object_dt``): order of the objects, padding, the
causal mask over time, and one checkpoint for every scene size. No simulator."""

import io

import numpy as np
import pytest
import torch
from conftest import rollout_episode

from policies.core.macro_actions import POINTER_ACTIONS, PUT_DOWN_INDEX, from_padded, padded_table, to_padded
from policies.core.objects import CUBE_FIELDS, CUBES_START, HEADER_FIELDS, MAX_CUBES, MAX_SLOTS, SLOTS_START, permute_objects
from policies.core.tasks import get_task
from policies.models.object_dt import ObjectDT, ObjectModelConfig


def _episode(task: str, n: int, steps: int, seed: int = 0):
    """(states (T, D), padded actions (T,)): a legal random walk in the symbolic model."""
    from policies.core.symbolic_backend import SymbolicPrimitiveController

    spec = get_task(task, num_cubes=n, state_layout="objects")
    rng = np.random.default_rng(seed)
    controller = SymbolicPrimitiveController(spec)
    state = controller.reset(seed=seed)
    states, actions = [], []
    for _ in range(steps):
        legal = [a for a in range(spec.num_actions) if spec.inapplicable_reason(state, a) is None]
        a = int(rng.choice(legal))
        states.append(state)
        actions.append(to_padded(a, n))
        controller.execute(a)
        state = controller.abstract_state()
    return np.stack(states).astype(np.float32), np.array(actions)


def _model(seed: int = 0, **options) -> ObjectDT:
    torch.manual_seed(seed)
    return ObjectDT(ObjectModelConfig(embed_dim=32, set_layers=1, layers=2, heads=2, dropout=0.0, **options)).eval()


def _expert_episode(task: str, n: int, seed: int = 0) -> np.ndarray:
    """(T + 1, D) states of the planner's episode from the scene of ``seed``, its goal state last."""
    from policies.core.symbolic_backend import SymbolicPrimitiveController

    spec = get_task(task, num_cubes=n, state_layout="objects")
    controller = SymbolicPrimitiveController(spec)
    states = [controller.reset(seed=seed)]
    for a in spec.optimal_plan(states[0]):
        controller.execute(a)
        states.append(controller.abstract_state())
    assert spec.is_success(states[-1])
    return np.stack(states).astype(np.float32)


def _logits(model, states, actions):
    t = len(states)
    return model(torch.tensor(states)[None], torch.tensor(actions)[None], torch.arange(t)[None],
                 torch.ones(1, t, dtype=torch.bool))[0]


def _relist_action(a: int, cube_order, slot_order) -> int:
    """The padded action ``a`` after relisting the objects (new token i = old token order[i])."""
    if a == PUT_DOWN_INDEX:
        return a
    block, target = divmod(a, MAX_CUBES)
    order = slot_order if block == 2 else cube_order
    return block * MAX_CUBES + int(np.flatnonzero(order == target)[0])


def test_relisting_a_scene_keeps_its_relations():
    from policies.core.objects import split_objects
    from policies.core.scene import scene_of

    states, _ = _episode("stack", 4, 3, seed=2)
    scene, order = scene_of(4), np.array([2, 0, 3, 1, 4, 5])  # new cube i = old cube order[i]
    old, new = split_objects(states[-1]), split_objects(permute_objects(states[-1], order))
    rename = {int(o): i for i, o in enumerate(order)}

    def renamed(code):  # an old support code in the new numbering
        cube = scene.supporting_cube(code)
        return scene.on_cube(rename[cube]) if cube >= 0 else code

    assert new.goal_supports.tolist() == [renamed(old.goal_supports[o]) for o in order[:4]]
    assert new.supports.tolist() == [renamed(old.supports[o]) for o in order[:4]]
    np.testing.assert_allclose(new.cube_pos, old.cube_pos[order[:4]])
    with pytest.raises(ValueError, match="permutations"):
        permute_objects(states[-1], [0, 0, 1, 2, 3, 4])


def test_padded_actions_round_trip_for_every_scene_size():
    for n in (3, 4, 5, 6):
        table = padded_table(n)
        assert len(set(table.tolist())) == 3 * n + 1 and table.max() < POINTER_ACTIONS
        assert [from_padded(p, n) for p in table] == list(range(3 * n + 1))
    with pytest.raises(ValueError, match="no object"):
        from_padded(4, 3)  # pick of a fifth cube in a 3-cube scene


@pytest.mark.parametrize("task,n,options", [("stack", 4, {}), ("sort", 4, {}), ("stack", 5, {}),
                                            ("stack", 5, {"heights": "relative", "settled": True}),
                                            ("sort", 4, {"heights": "relative", "settled": True})])
def test_relisting_the_objects_relists_the_logits_the_same_way(task, n, options):
    states, actions = _episode(task, n, 6, seed=n)
    rng = np.random.default_rng(1)
    cube_order = np.concatenate([rng.permutation(n), np.arange(n, MAX_CUBES)])
    slot_order = np.concatenate([rng.permutation(n), np.arange(n, MAX_SLOTS)])
    relisted = np.stack([permute_objects(s, cube_order, slot_order) for s in states])
    relisted_actions = np.array([_relist_action(a, cube_order, slot_order) for a in actions])
    model = _model(**options)
    with torch.no_grad():
        before, after = _logits(model, states, actions), _logits(model, relisted, relisted_actions)
    # padded index p of the relisted scene is padded index relist^-1(p) of the original
    source = [next(q for q in range(POINTER_ACTIONS) if _relist_action(q, cube_order, slot_order) == p)
              for p in range(POINTER_ACTIONS)]
    torch.testing.assert_close(after, before[:, source], atol=1e-5, rtol=1e-4)
    assert not torch.allclose(before[:, :n], before[:, [*reversed(range(n))]], atol=1e-4)  # not constant over cubes


def test_relative_heights_read_a_six_cube_tower_as_a_two_cube_one():
    from policies.core.geometry import CUBE_HALF_SIZE
    edge = 2 * CUBE_HALF_SIZE
    from policies.models.object_dt import cube_features

    goal = torch.tensor(_expert_episode("stack", 6, seed=3)[-1])  # one tower of six
    cubes = goal[CUBES_START:SLOTS_START].reshape(MAX_CUBES, -1)
    tcp = goal[HEADER_FIELDS["tcp"]]
    z = cubes[:, CUBE_FIELDS["pose"]][:, 2]
    absolute, relative = cube_features(cubes, tcp), cube_features(cubes, tcp, "relative")
    assert relative.shape[-1] == absolute.shape[-1] - 1
    levels = torch.argsort(z)
    # absolute: every level a new height; relative: each cube one edge over the cube below it
    assert (torch.diff(absolute[levels, 2]) > 0.8 * edge).all()
    torch.testing.assert_close(relative[levels[1:], 2], torch.full((5,), edge), atol=3e-3, rtol=0)
    assert relative[:, 2].max() < 1.5 * edge < z.max()
    torch.testing.assert_close(relative[:, -2:], absolute[:, -3:-1])  # the horizontal offsets to the TCP


@pytest.mark.parametrize("task,n", [("stack", 6), ("sort", 5)])
def test_settled_flags_follow_the_plan_level_by_level(task, n):
    from policies.models.object_dt import settled_cubes

    states = torch.tensor(_expert_episode(task, n, seed=4))
    flags = settled_cubes(states[:, CUBES_START:SLOTS_START].reshape(len(states), MAX_CUBES, -1))
    assert (flags[:, n:] == 0).all()  # padding
    counts = flags[:, :n].sum(-1)
    assert counts[-1] == n and counts[0] < n
    assert (torch.diff(counts) >= 0).all()  # the planner never undoes a settled cube
    if task == "stack":  # scattered cubes: only the tower's base can be in place yet
        assert counts[0] <= 1
        # the finished tower with its base's goal moved elsewhere: no cube over it is settled either
        cubes = states[-1, CUBES_START:SLOTS_START].reshape(MAX_CUBES, -1).clone()
        base = int(torch.argmin(cubes[:n, CUBE_FIELDS["pose"]][:, 2]))
        goal, goal_at = CUBE_FIELDS["goal"], CUBE_FIELDS["goal_at"]
        cubes[base, goal] = torch.tensor([0.0, 1.0, 0.0, 0.0])  # on a cube ...
        cubes[base, goal_at] = 0.0
        cubes[base, goal_at.start + (base + 1) % n] = 1.0  # ... that is not under it
        assert settled_cubes(cubes)[:n].sum() == 0


def test_padding_objects_are_never_chosen_and_do_not_matter():
    states, actions = _episode("stack", 3, 5)
    model = _model()
    with torch.no_grad():
        logits = _logits(model, states, actions)
    absent = [block * MAX_CUBES + i for block in range(3) for i in range(3, MAX_CUBES)]
    assert torch.isinf(logits[:, absent]).all() and torch.isfinite(logits[:, padded_table(3)]).all()
    probs = logits.softmax(-1)
    assert (probs[:, absent] == 0).all() and torch.allclose(probs.sum(-1), torch.ones(len(states)))
    # moving the padding tokens in front of the scene's tokens changes nothing the scene has
    cube_order = np.array([3, 4, 0, 5, 1, 2])  # new token 2 is old cube 0, ...
    moved = np.stack([permute_objects(s, cube_order, np.arange(MAX_SLOTS)) for s in states])
    moved_actions = np.array([_relist_action(a, cube_order, np.arange(MAX_SLOTS)) for a in actions])
    with torch.no_grad():
        again = _logits(model, moved, moved_actions)
    for a in padded_table(3):
        torch.testing.assert_close(again[:, _relist_action(int(a), cube_order, np.arange(MAX_SLOTS))], logits[:, a],
                                   atol=1e-5, rtol=1e-4)


def test_a_scene_never_attends_to_its_padding_tokens():
    states, actions = _episode("sort", 3, 4, seed=5)
    model = _model()
    with torch.no_grad():
        clean = _logits(model, states, actions)
    padding = [1 + i for i in range(3, MAX_CUBES)] + [1 + MAX_CUBES + k for k in range(3, MAX_SLOTS)]  # token positions

    def scramble(module, args):  # whatever the padding tokens hold entering the set encoder
        x, mask = args
        x = x.clone()
        x[:, padding] = 100 * torch.randn_like(x[:, padding])
        return x, mask

    handle = model.set_blocks[0].register_forward_pre_hook(scramble)
    try:
        with torch.no_grad():
            scrambled = _logits(model, states, actions)
    finally:
        handle.remove()
    torch.testing.assert_close(scrambled, clean)


def test_the_future_never_changes_a_decision():
    states, actions = _episode("sort", 4, 6, seed=3)
    model = _model()
    changed_states, changed_actions = states.copy(), actions.copy()
    changed_states[4:] = _episode("sort", 4, 6, seed=9)[0][4:]
    changed_actions[3:] = PUT_DOWN_INDEX  # a_3 is step 4's previous action: it may change step 4 on
    with torch.no_grad():
        a, b = _logits(model, states, actions), _logits(model, changed_states, changed_actions)
    torch.testing.assert_close(a[:4], b[:4])
    assert not torch.allclose(a[4:], b[4:])


def test_without_history_a_decision_reads_its_own_state_only():
    states, actions = _episode("stack", 4, 5, seed=3)
    torch.manual_seed(0)
    model = ObjectDT(ObjectModelConfig(embed_dim=32, set_layers=1, heads=2, dropout=0.0, history=False)).eval()
    other_states, other_actions = _episode("stack", 4, 5, seed=8)
    other_states[-1], other_actions[-1] = states[-1], actions[-1]  # another past, the same last state
    with torch.no_grad():
        a, b = _logits(model, states, actions), _logits(model, other_states, other_actions)
    torch.testing.assert_close(a[-1], b[-1])
    assert not torch.allclose(a[0], b[0])
    assert not model.blocks  # no Transformer over time


def test_packed_episodes_compute_what_they_compute_alone():
    first, second = _episode("stack", 4, 4, seed=1), _episode("sort", 5, 3, seed=2)
    model = _model()
    with torch.no_grad():
        alone = [_logits(model, *first), _logits(model, *second)]
        states = torch.tensor(np.concatenate([first[0], second[0]]))[None]
        actions = torch.tensor(np.concatenate([first[1], second[1]]))[None]
        timesteps = torch.tensor([0, 1, 2, 3, 0, 1, 2])[None]
        segments = torch.tensor([0, 0, 0, 0, 1, 1, 1])[None]
        packed = model(states, actions, timesteps, torch.ones(1, 7, dtype=torch.bool), segments=segments)[0]
    torch.testing.assert_close(packed[:4], alone[0], atol=1e-5, rtol=1e-4)
    torch.testing.assert_close(packed[4:], alone[1], atol=1e-5, rtol=1e-4)


def test_one_checkpoint_acts_in_scenes_of_every_size():
    model = _model()
    buffer = io.BytesIO()
    torch.save({"config": model.cfg.to_dict(), "model": model.state_dict()}, buffer)
    buffer.seek(0)
    saved = torch.load(buffer, weights_only=True)
    loaded = ObjectDT(ObjectModelConfig(**saved["config"])).eval()
    loaded.load_state_dict(saved["model"])
    for task, sizes in (("stack", (3, 4, 5, 6)), ("sort", (3, 4, 5))):
        for n in sizes:
            states, actions = _episode(task, n, 3, seed=n)
            with torch.no_grad():
                a, b = _logits(model, states, actions), _logits(loaded, states, actions)
            torch.testing.assert_close(a, b)
            assert torch.isfinite(a[:, padded_table(n)]).all()
            choice = int(a[-1].argmax())
            assert 0 <= from_padded(choice, n) < 3 * n + 1  # always an action of this scene


def _macro_episode(task: str, n: int, actions, seed: int, layout: str = "objects"):
    """A MacroEpisode of the symbolic model playing ``actions`` (the scene's own indices; None:
    the optimal plan) from the scene of ``seed``, in ``layout``."""
    from policies.core.symbolic_backend import SymbolicPrimitiveController

    spec = get_task(task, num_cubes=n, state_layout=layout)
    controller = SymbolicPrimitiveController(spec)
    states = [controller.reset(seed=seed)]
    actions = spec.optimal_plan(states[0]) if actions is None else actions
    for a in actions:
        controller.execute(a)
        states.append(controller.abstract_state())
    return rollout_episode(task, spec, states, actions, seed, "expert" if spec.is_success(states[-1]) else "random")


@pytest.mark.parametrize("task,n", [("stack", 4), ("sort", 5)])
def test_relabelling_and_detours_in_the_object_layout(task, n):
    from policies.core.tasks import goal_of, symbolic_goal_reached, symbolic_state
    from policies.data.sequences import DataDistances, PlanLengths, detours, hindsight

    expert = _macro_episode(task, n, None, seed=11)
    assert expert.success and len(expert.actions) == expert.optimal_plan_length
    np.testing.assert_array_equal(detours(expert.states, PlanLengths()), 0)  # every step on a shortest path
    data = DataDistances([expert])
    assert data(expert.states[0]) == expert.optimal_plan_length  # the data show the way it took
    # a failed episode: cube 0 onto cube 1, then cube 2 picked and put down: relabelled with what it reached
    failed = _macro_episode(task, n, [0, n + 1, 2, 3 * n], seed=11)
    assert not failed.success
    new = hindsight(failed)
    assert new is not None and new.success and len(new.actions) == 2  # cut where cube 0 first lies on cube 1
    goal = goal_of(new.states[-1])
    assert symbolic_goal_reached(symbolic_state(new.states[-1]), goal)
    assert all((goal_of(s) == goal).all() for s in new.states)  # the relabelled goal on every step
    assert not all(symbolic_goal_reached(symbolic_state(s), goal) for s in new.states[:-1])  # cut where it first holds


@pytest.mark.parametrize("options", [{}, {"heights": "relative", "settled": True}, {"previous_action": False}])
def test_trained_on_three_and_four_cubes_one_checkpoint_acts_with_five(tmp_path, options):
    from policies.core.symbolic_backend import SymbolicPrimitiveController
    from policies.data.dataset import write_dataset
    from policies.methods import get_method
    from policies.methods.checkpoint import load_checkpoint
    from policies.methods.mtgc_dt import TrainConfig, train

    episodes = [_macro_episode(task, n, None, seed=s) for task, n in (("stack", 3), ("sort", 3), ("stack", 4),
                                                                       ("sort", 4)) for s in (1, 2)]
    episodes.append(_macro_episode("stack", 4, [0, 4 + 1, 2, 3 * 4], seed=3))  # a failed one, relabelled
    data = str(tmp_path / "mixed.h5")
    write_dataset(data, episodes)
    cfg = TrainConfig(architecture="objects", embed_dim=16, set_layers=1, layers=1, heads=2, steps=6, batch_size=4,
                      **options)
    result = train(cfg, str(tmp_path / "run"), data, progress=False)
    assert result["steps"] == 6 and np.isfinite(result["final_loss"])
    ckpt = load_checkpoint(str(tmp_path / "run" / "ckpt.pt"))  # weights_only
    policy = get_method("mtgc_dt").load_policy(ckpt)
    assert {k: ckpt["meta"]["model_config"][k] for k in options} == options  # the options come back
    for task, n in (("stack", 5), ("sort", 5), ("stack", 6), ("stack", 3)):
        spec = get_task(task, num_cubes=n, state_layout="objects")
        controller = SymbolicPrimitiveController(spec)
        state = controller.reset(seed=7)
        policy.reset()
        for _ in range(5):  # whatever it chooses is an action of this scene
            action = policy.act(state)
            assert 0 <= action < spec.num_actions
            controller.execute(action)
            state = controller.abstract_state()
    with pytest.raises(ValueError, match="variant"):
        train(TrainConfig(architecture="objects", variant="rtg"), str(tmp_path / "rtg"), data, progress=False)


@pytest.mark.parametrize("options", [{}, {"history": False}, {"previous_action": False}], ids=str)
def test_the_policy_step_by_step_decides_what_the_whole_history_decides(options):
    """Also for the models without the previous action, whose training never shows them one: the
    policy must not hand them its last action either."""
    from policies.core.symbolic_backend import SymbolicPrimitiveController
    from policies.models.policy import ObjectDTPolicy

    model = _model(seed=4, **options)
    spec = get_task("sort", num_cubes=4, state_layout="objects")
    controller = SymbolicPrimitiveController(spec)
    state = controller.reset(seed=2)
    policy = ObjectDTPolicy(model)
    policy.seed_episode(0)
    policy.temperature = 1.0  # sampled: the walk visits several actions
    states, chosen, scores = [], [], []
    for _ in range(8):
        states.append(state)
        chosen.append(policy.act(state))
        scores.append(policy.last_scores)
        controller.execute(chosen[-1])
        state = controller.abstract_state()
    table = padded_table(4)
    with torch.no_grad():
        logits = _logits(model, np.stack(states), table[chosen])
    torch.testing.assert_close(torch.stack(scores), logits[:, table], atol=1e-5, rtol=1e-4)  # the cache changes nothing
    assert len(set(chosen)) > 1
    torch.manual_seed(0)  # past its timestep embedding the policy goes on with the latest steps
    short = ObjectDTPolicy(ObjectDT(ObjectModelConfig(embed_dim=16, set_layers=1, layers=1, heads=2, max_steps=3)))
    assert all(0 <= short.act(s) < spec.num_actions for s in states)


def test_datasets_of_both_layouts_and_several_sizes_convert_into_one(tmp_path):
    from demos.convert import to_dataset
    from policies.core.objects import from_vector
    from policies.data.dataset import DatasetError, load_dataset, write_dataset

    three = [_macro_episode("stack", 3, None, seed=s, layout="vector") for s in (1, 2)]
    four = [_macro_episode("sort", 4, None, seed=3)]
    write_dataset(str(tmp_path / "three.h5"), three)
    write_dataset(str(tmp_path / "four.h5"), four)
    inputs = [str(tmp_path / "three.h5"), str(tmp_path / "four.h5")]
    with pytest.raises(DatasetError, match="layouts"):
        to_dataset(inputs, str(tmp_path / "as_recorded.h5"))
    report = to_dataset(inputs, str(tmp_path / "mixed.h5"), layout="objects")
    assert report.episodes == 3 and report.tasks == {"stack": 2, "sort": 1}
    mixed = load_dataset(str(tmp_path / "mixed.h5")).episodes()
    assert [e.num_cubes for e in mixed] == [3, 3, 4] and {e.state_layout for e in mixed} == {"objects"}
    np.testing.assert_array_equal(mixed[0].states, np.stack([from_vector(s) for s in three[0].states]))
    np.testing.assert_array_equal(mixed[0].actions, three[0].actions)  # each scene keeps its own vocabulary
    np.testing.assert_array_equal(mixed[2].states, four[0].states)
