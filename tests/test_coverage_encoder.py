"""``--encoder groups``: the per-UAV features of Li et al.'s state on hand-built layouts, and the networks on them."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from mghdata.coverage.env import CoverageEnv
from mghdata.coverage.li2019 import observation
from mghdata.errors import BadArgumentError
from train.coverage_encoder import GroupFeatures, group_feature_size
from train.discrete import ActorCritic, QNetwork, RLConfig

GRID = 40


def state(uavs: list[tuple[int, int]], users: list[list[tuple[int, int]]]) -> torch.Tensor:
    """Li et al.'s state of UAV cells and, per UAV, the cells of the users it serves."""
    maps = np.zeros((len(uavs), GRID, GRID), dtype=np.float32)
    for b, cells in enumerate(users):
        for x, y in cells:
            maps[b, x, y] += 1.0
    return torch.as_tensor(observation(np.array(uavs), maps, GRID))[None]


def test_each_slot_finds_its_uav_and_the_offset_to_its_users():
    uavs = [(10, 10), (30, 10), (10, 35)]
    users = [[(12, 10), (14, 10)], [(30, 6), (30, 6), (30, 9)], [(5, 30)]]  # slot 1: two users share a cell
    f = GroupFeatures(3, GRID)(state(uavs, users))[0]
    assert f.shape == (3, group_feature_size(3))
    np.testing.assert_allclose(f[:, :2] * GRID, uavs)  # which UAV each slot is
    np.testing.assert_allclose(f[:, 2:4] * 10, [[3, 0], [0, -3], [-5, -5]])  # to its users' centroid, cells
    np.testing.assert_allclose(f[:, 4], [2 / 6, 3 / 6, 1 / 6])  # share of the users
    np.testing.assert_allclose(f[0, 5:9] * 10, [20, 0, 0, 25], atol=1e-5)  # slot 0 to the other UAVs, nearest first
    np.testing.assert_allclose(f[0, 9:13] * 10, [20, -3, -5, 20], atol=1e-5)  # to the other slots' centroids
    np.testing.assert_allclose(f[0, 13:], [3 / 6, 1 / 6])  # and their shares, in that order


def test_a_slot_serving_no_one_is_the_uav_no_other_slot_claimed():
    """The grid of UAVs is unlabelled: a slot without users cannot vote, so it gets the UAV left over; a cell
    holding two UAVs lists both."""
    f = GroupFeatures(3, GRID)(state([(10, 10), (10, 10), (30, 30)], [[(11, 10)], [], [(29, 30), (30, 28)]]))[0]
    np.testing.assert_allclose(f[:, :2] * GRID, [(10, 10), (10, 10), (30, 30)])
    assert f[1, 4] == 0 and torch.all(f[1, 2:4] == 0)  # no users: no share, centroid at its own cell


def test_features_find_the_uavs_in_the_env_as_it_flies():
    env = CoverageEnv(preset="li2019", grid_size=GRID, users_per_group=5)
    obs, _ = env.reset(seed=3)
    encoder, right, total = GroupFeatures(4, GRID), 0, 0
    env.action_space.seed(3)
    for _ in range(200):
        obs, *_ = env.step(env.action_space.sample())
        cells = (encoder(torch.as_tensor(obs)[None])[0, :, :2] * GRID).round().numpy()
        right += int((cells == env.sim.uavs).all(1).sum())
        total += 4
    assert right / total > 0.9


@pytest.mark.parametrize("cls", [ActorCritic, QNetwork])
def test_group_networks_give_joint_outputs_that_are_per_uav_sums(cls):
    n_obs = 5 * GRID * GRID
    model = cls(n_obs, 5 ** 4, (16,), factors=4, encoder="groups")
    obs = torch.as_tensor(np.stack([CoverageEnv(preset="li2019", grid_size=GRID).reset(seed=s)[0] for s in (0, 1)]))
    out = model.actor(obs) if cls is ActorCritic else model(obs)
    assert out.shape == (2, 625)
    terms = model.actor[1](model.actor[0](obs)) if cls is ActorCritic else model.q[1](model.q[0](obs))
    joint = terms.reshape(2, 4, 5)
    # joint action 1 + 5*2 moves UAV 0 by move 1, UAV 1 by move 2, the others stay (move 0)
    expected = joint[:, 0, 1] + joint[:, 1, 2] + joint[:, 2, 0] + joint[:, 3, 0]
    torch.testing.assert_close(out[:, 1 + 5 * 2], expected)
    if cls is ActorCritic:
        assert model.critic(obs).shape == (2, 1)


def test_groups_encoder_needs_the_association_state():
    with pytest.raises(BadArgumentError, match="li2019"):
        ActorCritic(2 * GRID * GRID, 625, (16,), factors=4, encoder="groups")
    assert RLConfig(algo="a2c", output="x", encoder="groups").factored
    with pytest.raises(BadArgumentError, match="encoder groups"):
        RLConfig(algo="a2c", output="x", env="CartPole-v1", encoder="groups")


def test_dueling_q_terms_are_a_value_plus_mean_free_advantages():
    model = QNetwork(5 * GRID * GRID, 5 ** 4, (16,), factors=4, encoder="groups", dueling=True)
    obs = torch.as_tensor(CoverageEnv(preset="li2019", grid_size=GRID).reset(seed=0)[0])[None]
    raw = model.q[1](model.q[0](obs)).reshape(4, 6)  # per slot: value, 5 advantages
    terms = model.q[2](raw.reshape(1, -1)).reshape(4, 5)
    torch.testing.assert_close(terms.mean(-1), raw[:, 0])  # the advantages average to zero
    torch.testing.assert_close(terms - terms[:, :1], raw[:, 1:] - raw[:, 1:2])  # and order the moves
    assert model(obs).shape == (1, 625)
    with pytest.raises(BadArgumentError, match="dueling"):
        RLConfig(algo="a2c", output="x", encoder="groups", dueling=True)
