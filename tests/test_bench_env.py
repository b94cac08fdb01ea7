"""The absolute-target wrapper over Meta-World (skip_cli.bench.env), on the real simulator."""

from __future__ import annotations

import math

import numpy as np
import pytest

from skip_cli.bench.env import (
    MAX_INNER_STEPS,
    TASKS,
    TOLERANCE,
    AbsoluteTargetEnv,
    WrapperSettings,
    evaluation_seeds,
    split_observation,
    task_spec,
)

# -- no simulator needed -------------------------------------------------------------------


def test_unknown_task_names_the_supported_ones() -> None:
    with pytest.raises(ValueError, match="pick-place-v3"):
        task_spec("pick-place-v2")


def test_settings_reject_non_positive_values() -> None:
    with pytest.raises(ValueError, match="tolerance"):
        WrapperSettings(tolerance=0.0)
    with pytest.raises(ValueError, match="max_travel"):
        WrapperSettings(max_travel=-0.01)
    with pytest.raises(ValueError, match="max_inner_steps"):
        WrapperSettings(max_inner_steps=0)


def test_evaluation_seeds_skip_demonstration_seeds() -> None:
    demo_seeds = [0, 1, 2, 1_000_000, 1_000_002]
    seeds = evaluation_seeds(4, exclude=demo_seeds)
    assert seeds == [1_000_001, 1_000_003, 1_000_004, 1_000_005]
    assert not set(seeds) & set(demo_seeds)
    assert evaluation_seeds(3, start=7) == [7, 8, 9]


def test_split_observation_names_meta_worlds_layout() -> None:
    raw = np.arange(39, dtype=np.float64)
    obs = split_observation(raw, ("puck",))
    assert list(obs) == [
        "robot0_eef_pos",
        "robot0_gripper_opening",
        "puck_pos",
        "puck_quat",
        "goal_pos",
    ]
    np.testing.assert_array_equal(obs["robot0_eef_pos"], [0, 1, 2])
    np.testing.assert_array_equal(obs["robot0_gripper_opening"], [3])
    np.testing.assert_array_equal(obs["puck_pos"], [4, 5, 6])
    np.testing.assert_array_equal(obs["puck_quat"], [7, 8, 9, 10])
    np.testing.assert_array_equal(obs["goal_pos"], [36, 37, 38])


# -- on the simulator ----------------------------------------------------------------------


@pytest.fixture(scope="module")
def env() -> AbsoluteTargetEnv:
    pytest.importorskip("metaworld")
    return AbsoluteTargetEnv("pick-place-v3")


def test_near_target_is_reached_within_tolerance(env: AbsoluteTargetEnv) -> None:
    env.reset(seed=3)
    target = env.eef_pos + np.array([0.02, -0.015, 0.03])
    result = env.step([*target, -1.0])
    assert result.reached
    assert np.linalg.norm(env.eef_pos - target) <= TOLERANCE
    np.testing.assert_allclose(result.obs["robot0_eef_pos"], env.eef_pos)
    assert 1 <= result.inner_steps < MAX_INNER_STEPS
    assert (env.executed_steps, env.sim_steps) == (1, result.inner_steps)


def test_far_target_takes_capped_inner_steps_and_counts_them(env: AbsoluteTargetEnv) -> None:
    env.reset(seed=4)
    start = env.mocap_pos
    target = np.array([0.15, 0.8, 0.3])
    distance = float(np.linalg.norm(target - start))
    assert distance > 0.2
    result = env.step([*target, -1.0])
    assert result.reached
    assert np.linalg.norm(env.eef_pos - target) <= TOLERANCE
    # The mocap moves at most max_travel per inner step, so the count has a floor.
    floor = math.ceil(distance / env.settings.max_travel)
    assert floor <= result.inner_steps <= env.settings.max_inner_steps
    np.testing.assert_allclose(env.mocap_pos, target, atol=1e-12)
    assert env.executed_steps == 1
    assert env.sim_steps == result.inner_steps

    # A second action adds one executed step and its own inner steps.
    back = env.step([*start, -1.0])
    assert env.executed_steps == 2
    assert env.sim_steps == result.inner_steps + back.inner_steps


def test_inner_step_cap_ends_an_action_short_of_a_far_target() -> None:
    pytest.importorskip("metaworld")
    with AbsoluteTargetEnv("pick-place-v3", max_inner_steps=5) as short:
        short.reset(seed=4)
        start = short.mocap_pos
        target = start + np.array([0.0, 0.2, 0.0])
        result = short.step([*target, -1.0])
        assert not result.reached
        assert result.inner_steps == 5
        assert short.sim_steps == 5
        # Five inner steps of at most 1 cm each.
        np.testing.assert_allclose(
            np.linalg.norm(short.mocap_pos - start), 5 * short.settings.max_travel, rtol=1e-9
        )


def test_targets_are_clipped_into_the_workspace(env: AbsoluteTargetEnv) -> None:
    env.reset(seed=5)
    low, _ = env.workspace
    here = env.eef_pos
    result = env.step([here[0], here[1], -1.0, -1.0])
    assert env.mocap_pos[2] == pytest.approx(low[2])
    assert result.reached
    assert env.eef_pos[2] > low[2] - TOLERANCE


def test_reset_by_seed_and_by_rand_vec_give_the_same_state(env: AbsoluteTargetEnv) -> None:
    first = env.reset(seed=11)
    state = env.sim_state()
    vec = env.rand_vec
    assert env.seed == 11
    env.reset(seed=12)
    assert not np.array_equal(env.rand_vec, vec)
    env.step([0.1, 0.7, 0.2, 1.0])
    again = env.reset(rand_vec=vec)
    assert env.seed is None
    np.testing.assert_array_equal(env.sim_state(), state)
    for key in env.obs_keys:
        np.testing.assert_array_equal(again[key], first[key])
    assert (env.executed_steps, env.sim_steps, env.succeeded) == (0, 0, False)


def test_seeds_give_distinct_initial_states(env: AbsoluteTargetEnv) -> None:
    vecs = {tuple(np.round(env.sample_rand_vec(s), 9)) for s in range(8)}
    assert len(vecs) == 8
    # pick-place's own rejection rule: puck and goal at least 15 cm apart in the plane.
    for vec in vecs:
        assert np.linalg.norm(np.subtract(vec[:2], vec[3:5])) >= 0.15


def test_execute_counts_a_chunk_step_by_step(env: AbsoluteTargetEnv) -> None:
    env.reset(seed=6)
    here = env.eef_pos
    lifts = (0.02, 0.05, 0.1, 0.12)
    chunk = np.array([[*(here + np.array([0.0, 0.0, d])), -1.0] for d in lifts])
    result = env.execute(chunk[:3])
    assert result.steps == 3
    assert result.last is not None
    assert env.executed_steps == 3
    assert env.sim_steps == result.inner_steps >= 3
    assert not result.success
    # A step limit stops a chunk part way.
    more = env.execute(chunk, max_steps=5)
    assert more.steps == 2
    assert env.executed_steps == 5


def test_bad_actions_are_rejected(env: AbsoluteTargetEnv) -> None:
    env.reset(seed=7)
    with pytest.raises(ValueError, match="4 finite numbers"):
        env.step([0.0, 0.6, 0.2])
    with pytest.raises(ValueError, match="4 finite numbers"):
        env.step([0.0, np.nan, 0.2, 0.0])
    with pytest.raises(ValueError, match="exactly one"):
        env.reset()


@pytest.mark.parametrize("task", sorted(TASKS))
def test_every_task_builds_with_its_named_objects(task: str) -> None:
    pytest.importorskip("metaworld")
    with AbsoluteTargetEnv(task) as e:
        obs = e.reset(seed=0)
        assert tuple(obs) == e.obs_keys
        assert obs["robot0_eef_pos"].shape == (3,)
        for name in e.spec.objects:
            assert obs[f"{name}_pos"].shape == (3,)
        # The goal is observable (Meta-World's MT setting), not zeros.
        assert np.linalg.norm(obs["goal_pos"]) > 0
