"""The UAV coverage simulator and ``mghdata/Coverage-v0``: channel, mobility, moves, greedy baseline."""

from __future__ import annotations

import copy
import math

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import mghdata  # noqa: F401  (registers the envs)
from mghdata.coverage.env import CoverageEnv
from mghdata.coverage.sim import (
    CoverageConfig,
    apply_moves,
    decode_joint_action,
    encode_joint_action,
    path_loss_db,
    rpgm_trace,
    sinr_db,
)


def test_path_loss_matches_the_3gpp_formula():
    assert path_loss_db(np.array([1.0, 10.0, 100.0]), 38.0, 30.0) == pytest.approx([38.0, 68.0, 98.0])
    assert path_loss_db(np.array([0.0]), 38.0, 30.0)[0] == 0.0  # the original's d = 0 convention


def test_sinr_against_hand_computed_values():
    cfg = CoverageConfig(n_uavs=2, users_per_group=1, shadowing_std_db=0.0)
    user = np.array([[0.0, 0.0]])
    # One UAV straight above (10 m), one 4 cells (20 m) away: 22.36 m slant range.
    # Received: 20 + 2 - 68 = -46 dBm and 20 + 2 - (38 + 30 log10 22.36) dBm; noise -121 dBm is negligible.
    near, far = 10.0, math.hypot(20.0, 10.0)
    expected = 30 * math.log10(far / near)
    got = sinr_db(np.array([[0, 0], [4, 0]]), user, cfg)[0]
    assert got == pytest.approx(expected, abs=1e-4)
    # Alone, the UAV is noise-limited: -46 - (-121) = 75 dB.
    alone = CoverageConfig(n_uavs=1, users_per_group=1, shadowing_std_db=0.0)
    assert sinr_db(np.array([[0, 0]]), user, alone)[0] == pytest.approx(75.0, abs=1e-6)
    # The original's planar distance: the UAV overhead is at d = 0 (no loss), the other at 20 m.
    planar = CoverageConfig(n_uavs=2, users_per_group=1, shadowing_std_db=0.0, planar_distance=True)
    assert sinr_db(np.array([[0, 0], [4, 0]]), user, planar)[0] == pytest.approx(38 + 30 * math.log10(20.0),
                                                                                   abs=1e-4)


def test_sinr_serves_each_user_from_its_best_uav_and_batches_layouts():
    cfg = CoverageConfig(n_uavs=2, users_per_group=1, shadowing_std_db=0.0)
    users = np.array([[0.0, 0.0], [40.0, 0.0]])
    layout = np.array([[0, 0], [40, 0]])
    one = sinr_db(layout, users, cfg)
    assert one[0] == pytest.approx(one[1])  # symmetric: each user has its own UAV overhead
    batch = sinr_db(np.stack([layout, layout[::-1]]), users, cfg)
    np.testing.assert_allclose(batch[0], one)
    np.testing.assert_allclose(batch[1], one)  # swapping the UAVs changes nothing for best-server users


def test_rpgm_keeps_users_near_their_group_reference():
    cfg = CoverageConfig()
    trace = rpgm_trace(cfg, np.random.default_rng(3), 300)
    assert trace.shape == (300, cfg.n_users, 2)
    assert trace.min() >= 0 and trace.max() <= cfg.grid_size - 1
    groups = np.repeat(np.arange(cfg.n_uavs), cfg.users_per_group)
    spread = []
    for positions in trace:
        centres = np.stack([positions[groups == g].mean(0) for g in range(cfg.n_uavs)])
        spread.append(np.linalg.norm(positions - centres[groups], axis=-1).mean())
    uniform = np.random.default_rng(0).uniform(0, cfg.grid_size - 1, (cfg.n_users, 2))
    centres = np.stack([uniform[groups == g].mean(0) for g in range(cfg.n_uavs)])
    uniform_spread = np.linalg.norm(uniform - centres[groups], axis=-1).mean()
    assert max(spread) < uniform_spread / 3  # groups stay groups, even while de-aggregating
    assert np.mean(spread[150:]) < 2.0  # and gather tightly while aggregating
    steps = np.linalg.norm(np.diff(trace, axis=0), axis=-1)
    assert steps.max() < cfg.user_speed + cfg.group_speed[1] + cfg.aggregation + 1e-9


def test_joint_action_digits_and_moves():
    assert decode_joint_action(1 * 5 ** 2, 4).tolist() == [0, 0, 1, 0]
    moves = np.array([[4, 3, 2, 1], [0, 0, 0, 0]])
    np.testing.assert_array_equal(decode_joint_action(encode_joint_action(moves), 4), moves)
    cfg = CoverageConfig(n_uavs=2, users_per_group=1, min_uav_separation_cells=2.0)
    uavs = np.array([[0, 0], [3, 0]])
    # UAV 0: -x would leave the arena (cancelled); UAV 1: -x goes to (2, 0), 2 cells from UAV 0: allowed.
    np.testing.assert_array_equal(apply_moves(uavs, np.array([2, 2]), cfg), [[0, 0], [2, 0]])
    # UAV 0 +x to (1, 0) first; then UAV 1 -x to (2, 0) would be 1 cell away: cancelled.
    np.testing.assert_array_equal(apply_moves(uavs, np.array([1, 2]), cfg), [[1, 0], [3, 0]])
    two_cells = CoverageConfig(n_uavs=2, users_per_group=1, uav_step_cells=2, min_uav_separation_cells=0)
    np.testing.assert_array_equal(apply_moves(uavs, np.array([3, 0]), two_cells), [[0, 2], [3, 0]])


@pytest.mark.parametrize("preset", ["li2019", "dissertation"])
def test_env_passes_gymnasium_checks_and_is_deterministic_by_seed(preset: str):
    env = gym.make("mghdata/Coverage-v0", preset=preset, grid_size=20, users_per_group=3)
    check_env(env.unwrapped)

    def rollout(seed: int) -> list[float]:
        e = CoverageEnv(preset=preset, grid_size=20, users_per_group=3)
        e.reset(seed=seed)
        e.action_space.seed(seed)
        return [e.step(e.action_space.sample())[1] for _ in range(20)]

    assert rollout(4) == rollout(4)
    assert rollout(4) != rollout(5)


def test_observation_grids_reward_and_episode_length():
    env = CoverageEnv(preset="dissertation", grid_size=30, users_per_group=5, reward="li2019")
    obs, info = env.reset(seed=1)
    assert obs.shape == (2, 30, 30) and obs.dtype == np.float32
    assert obs[0].sum() == env.cfg.n_uavs and obs[0][tuple(info["uavs"].T)].all()
    cells = np.clip(np.rint(info["users"]).astype(int), 0, 29)
    assert obs[1][tuple(cells.T)].all() and 1 <= obs[1].sum() <= env.cfg.n_users
    steps, truncated = 0, False
    while not truncated:
        obs, reward, terminated, truncated, info = env.step(0)
        steps += 1
        assert not terminated
        expected = max(info["mean_sinr_db"] / 20 - info["new_outages"] / env.cfg.n_users, -1.0)
        assert reward == pytest.approx(expected)
        assert info["outages"] == int((info["sinr_db"] <= 0).sum()) >= info["new_outages"]
    assert steps == env.cfg.episode_steps == 200


def test_li2019_preset_observes_association_maps_and_its_users_keep_moving_across_resets():
    env = CoverageEnv(preset="li2019", grid_size=40, users_per_group=5)
    assert env.cfg.uav_step_cells == 2 and env.cfg.freeze_cells == 4 and env.cfg.handover_steps == 3
    obs, info = env.reset(seed=3)
    assert obs.shape == (5, 40, 40) and obs[0].sum() == 4 and obs[1:].sum() == env.cfg.n_users
    assert np.array_equal(info["users"], np.floor(info["users"]))  # integer cells, as the original's
    for _ in range(5):
        obs, *_, info = env.step(0)
    last = info["users"]
    assert obs[1:].sum(axis=(1, 2)).tolist() == np.bincount(env.sim.serving, minlength=4).tolist()
    _, again = env.reset()  # unseeded: the generator runs on, the episode starts where the users are
    assert np.abs(again["users"] - last).max() <= 7  # two generator steps of < 3 cells, and the truncation
    _, first = CoverageEnv(preset="li2019", grid_size=40, users_per_group=5).reset(seed=3)
    assert not np.array_equal(again["users"], first["users"])
    assert np.array_equal(env.reset(seed=3)[1]["users"], first["users"])  # seeded: the same episode again


def test_fixed_trace_replays_the_same_users_whatever_the_seed():
    a = CoverageEnv(grid_size=30, users_per_group=3, fixed_trace_seed=7)
    b = CoverageEnv(grid_size=30, users_per_group=3, fixed_trace_seed=7)
    _, ia = a.reset(seed=1)
    _, ib = b.reset(seed=2)
    np.testing.assert_array_equal(ia["users"], ib["users"])
    for _ in range(5):
        ia, ib = a.step(3)[-1], b.step(3)[-1]
        np.testing.assert_array_equal(ia["users"], ib["users"])
        assert not np.array_equal(ia["sinr_db"], ib["sinr_db"])  # shadowing still follows the seed
    training = CoverageEnv(grid_size=30, users_per_group=3)
    assert not np.array_equal(training.reset(seed=1)[1]["users"], training.reset(seed=2)[1]["users"])


def test_oracle_is_never_worse_than_staying_on_the_next_step():
    env = CoverageEnv(preset="dissertation", shadowing_std_db=0.0)
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    better = 0
    for _ in range(40):
        greedy, stay = copy.deepcopy(env), copy.deepcopy(env)
        g = greedy.step(greedy.oracle_action())[-1]["mean_sinr_db"]
        s = stay.step(0)[-1]["mean_sinr_db"]
        assert g >= s - 1e-9
        better += g > s + 1e-6
        env.step(int(rng.integers(env.action_space.n)))
    assert better > 10  # and it does move when moving helps


def test_gradient_baseline_never_stays_and_fares_as_the_dissertation_says():
    """The paper's greedy on the test protocol: a median near its −3.00 dB and most users in outage."""
    from mghdata.coverage.log import baseline_pilot
    from mghdata.coverage.protocol import fly_test, test_env

    env = test_env({"preset": "li2019"}, warmup=100, steps=400)
    env.reset(seed=0)
    assert all(0 not in decode_joint_action(env.gradient_action(), 4) for _ in range(5))
    sinr = fly_test(env, baseline_pilot("gradient"), seed=0, warmup=100)
    assert sinr.shape == (400, 40)
    assert np.median(sinr) < 2.0 and (sinr <= 0).mean() > 0.4


def test_unknown_settings_are_rejected():
    with pytest.raises(TypeError, match="grid_sise"):
        CoverageEnv(grid_sise=10)
    with pytest.raises(ValueError, match="reward"):
        CoverageEnv(reward="throughput")
    with pytest.raises(ValueError, match="preset"):
        CoverageEnv(preset="li2020")
