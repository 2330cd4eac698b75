"""The original Li et al. (2019) mechanics of ``mghdata.coverage.li2019``, on hand-built cases."""

from __future__ import annotations

import copy
import itertools
import warnings

import numpy as np
import pytest

from mghdata.coverage.li2019 import (
    ORIGINAL_TO_OURS,
    OURS_TO_ORIGINAL,
    Handover,
    Li2019Mobility,
    cells,
    fork_reward,
    gradient_moves,
    li2019_moves,
    li2019_reward,
    observation,
    reflect_edges,
)
from mghdata.coverage.sim import CoverageConfig, sinr_db, sinr_matrix_db

STAY, PX, MX, PY, MY = range(5)  # our move ids (sim.MOVES order)


# --- moves -----------------------------------------------------------------------------------------

def test_move_id_mapping_matches_the_original_order():
    # Original: 0 +x, 1 -x, 2 +y, 3 -y, 4 stay.
    assert list(ORIGINAL_TO_OURS) == [PX, MX, PY, MY, STAY]
    assert list(ORIGINAL_TO_OURS[OURS_TO_ORIGINAL]) == list(range(5))
    uav = np.array([[25, 25]])
    for move, cell in [(STAY, [25, 25]), (PX, [27, 25]), (MX, [23, 25]), (PY, [25, 27]), (MY, [25, 23])]:
        assert li2019_moves(uav, np.array([move])).tolist() == [cell]


@pytest.mark.parametrize("gap", [(4, 0), (0, 4), (2, 3)])
def test_uavs_within_four_cells_stay_put_whatever_the_actions(gap):
    uavs = np.array([[41, 41], [41 + gap[0], 41 + gap[1]]])
    for moves in itertools.product(range(5), repeat=2):
        assert li2019_moves(uavs, np.array(moves)).tolist() == uavs.tolist(), moves


def test_uavs_five_cells_apart_can_move():
    uavs = np.array([[41, 41], [46, 41]])
    assert li2019_moves(uavs, np.array([MX, PX])).tolist() == [[39, 41], [48, 41]]
    assert li2019_moves(uavs, np.array([PY, MY])).tolist() == [[41, 43], [46, 39]]


def test_a_uav_may_move_into_the_zone_and_the_pair_then_freezes():
    uavs = np.array([[25, 25], [31, 25]])
    moved = li2019_moves(uavs, np.array([PX, STAY]))
    assert moved.tolist() == [[27, 25], [31, 25]]  # only the start cell is checked: now 4 apart
    for moves in itertools.product(range(5), repeat=2):
        assert li2019_moves(moved, np.array(moves)).tolist() == moved.tolist()


def test_freeze_checks_earlier_uavs_after_their_move_and_later_ones_before():
    # UAV 0 (6 apart) moves toward UAV 1; UAV 1 then sees UAV 0 at its new cell, 4 away: frozen.
    # With simultaneous (pre-move) checks both would have moved, to 27 and 29.
    uavs = np.array([[25, 25], [31, 25]])
    assert li2019_moves(uavs, np.array([PX, MX])).tolist() == [[27, 25], [31, 25]]
    # UAV 0 checks UAV 1 at its old cell (5 away), so it moves although UAV 1 then comes closer.
    uavs = np.array([[25, 25], [30, 25]])
    assert li2019_moves(uavs, np.array([PX, MX])).tolist() == [[27, 25], [30, 25]]
    # A third UAV far away is unaffected by the pair.
    uavs = np.array([[25, 25], [29, 25], [75, 75]])
    assert li2019_moves(uavs, np.array([MX, PX, MY])).tolist() == [[25, 25], [29, 25], [75, 73]]


def test_moves_are_batched_like_apply_moves():
    uavs = np.array([[25, 25], [31, 25], [75, 25], [75, 75]])
    batch = np.array(list(itertools.product(range(5), repeat=4)))
    together = li2019_moves(uavs, batch)
    assert together.shape == (625, 4, 2)
    for moves, cell in zip(batch[::37], together[::37]):
        assert li2019_moves(uavs, moves).tolist() == cell.tolist()


def test_boundary_drops_moves_at_the_strict_bounds():
    uav = np.array([[25, 25]])
    for move, axis, end in [(PX, 0, 99), (MX, 0, 3), (PY, 1, 99), (MY, 1, 3)]:
        cell = uav
        for _ in range(100):
            cell = li2019_moves(cell, np.array([move]))
        assert cell[0, axis] == end and cell[0, 1 - axis] == 25, (move, cell)
    # 99 + 2 = 101 is not < 100 and 3 - 2 = 1 is not > 1; 97 -> 99 and 5 -> 3 are fine.
    assert li2019_moves(np.array([[97, 5]]), np.array([PX])).tolist() == [[99, 5]]
    assert li2019_moves(np.array([[97, 5]]), np.array([MY])).tolist() == [[97, 3]]
    # Strict against the original's 1-based bounds [1, 100]: 98 -> 100 and 3 -> 1 are dropped, 4 -> 2 is not.
    assert li2019_moves(np.array([[98, 4]]), np.array([PX])).tolist() == [[98, 4]]
    assert li2019_moves(np.array([[98, 4]]), np.array([MY])).tolist() == [[98, 2]]
    # A move along one axis is not blocked by the other axis sitting at a bound.
    assert li2019_moves(np.array([[99, 1]]), np.array([MX])).tolist() == [[97, 1]]


# --- mobility --------------------------------------------------------------------------------------

def _phases(mobility: Li2019Mobility, steps: int) -> list[bool]:
    out = []
    for _ in range(steps):
        out.append(mobility.aggregating)
        mobility.next()
    return out


def test_rpgm_schedule_200_aggregating_then_100_deaggregating_and_10_aggregating():
    raw = Li2019Mobility(np.random.default_rng(0), warmup=0)
    assert _phases(raw, 420) == [True] * 200 + [False] * 100 + [True] * 10 + [False] * 100 + [True] * 10
    warmed = Li2019Mobility(np.random.default_rng(0))  # the 200 warm-up steps use up the first aggregation
    expected = ([False] * 100 + [True] * 10) * 3 + [False] * 70
    assert _phases(warmed, 400) == expected


def test_warm_up_is_200_steps_and_the_generator_continues():
    warmed = Li2019Mobility(np.random.default_rng(5))
    raw = Li2019Mobility(np.random.default_rng(5), warmup=0)
    raw.trace(200)
    first = raw.next()
    np.testing.assert_array_equal(warmed.next(), first)
    assert not np.array_equal(warmed.next(), first)  # no restart between calls


def test_trace_is_reproducible_from_a_seed_and_stays_in_the_arena():
    a = Li2019Mobility(np.random.default_rng(3)).trace(50)
    b = Li2019Mobility(np.random.default_rng(3)).trace(50)
    assert a.shape == (50, 40, 2)
    np.testing.assert_array_equal(a, b)
    assert a.min() >= 0.0 and a.max() <= 100.0
    assert not np.array_equal(a, Li2019Mobility(np.random.default_rng(4)).trace(50))


def _one_group(n: int, phase_aggregating: bool) -> Li2019Mobility:
    m = Li2019Mobility(np.random.default_rng(1), group_sizes=(n,), warmup=0)
    if not phase_aggregating:
        m._aggregating, m._deaggregating = 0, 100
    m.leg_left[:] = 100.0
    return m


def test_one_step_is_walk_plus_group_step_plus_pull_while_aggregating():
    m = _one_group(1, phase_aggregating=True)
    m.nodes[:] = [[50.0, 50.0]]
    m._walk = np.array([[1.0, 0.0]])
    m.centres[:] = [[60.0, 50.0]]
    m.heading[:] = [[0.0, 1.0]]
    m.speed[:] = [0.5]
    # Walked user (51, 50); moved centre (60, 50.5): pull 0.8 toward it, plus the group's step (0, 0.5).
    pull = 0.8 * np.array([9.0, 0.5]) / np.hypot(9.0, 0.5)
    np.testing.assert_allclose(m.next()[0], np.array([51.0, 50.5]) + pull)
    np.testing.assert_allclose(m.centres[0], [60.0, 50.5])
    m2 = _one_group(1, phase_aggregating=False)
    m2.nodes[:] = [[50.0, 50.0]]
    m2._walk = np.array([[0.0, -1.0]])
    m2.centres[:] = [[60.0, 50.0]]
    m2.heading[:] = [[1.0, 0.0]]
    m2.speed[:] = [0.5]
    np.testing.assert_allclose(m2.next()[0], [50.5, 49.0])  # no pull while de-aggregating


def test_reflect_edges_mirrors_members_and_flips_the_group_heading_once_per_edge():
    points = np.array([[-0.5, 10.0], [-1.0, 20.0], [101.0, 20.0], [50.0, 50.0], [50.0, 100.5]])
    group_of = np.array([0, 0, 1, 1, 2])
    heading = np.array([[-0.6, 0.8], [0.6, -0.8], [0.0, 1.0]])
    reflect_edges(points, group_of, heading, 100.0)
    np.testing.assert_allclose(points, [[0.5, 10.0], [1.0, 20.0], [99.0, 20.0], [50.0, 50.0], [50.0, 99.5]])
    # Group 0: two members crossed x < 0, flipped once; group 1: one member crossed x > 100; group 2: y.
    np.testing.assert_allclose(heading, [[0.6, 0.8], [-0.6, -0.8], [0.0, -1.0]])
    # Members on opposite edges in one step flip the component twice.
    points = np.array([[-0.5, 10.0], [100.5, 10.0]])
    heading = np.array([[0.6, 0.8]])
    reflect_edges(points, np.array([0, 0]), heading, 100.0)
    np.testing.assert_allclose(heading, [[0.6, 0.8]])


def test_group_turns_when_any_member_crosses_but_its_centre_is_not_reflected():
    m = _one_group(2, phase_aggregating=False)
    m.nodes[:] = [[0.0, 50.0], [30.0, 50.0]]
    m._walk = np.array([[-1.0, 0.0], [-1.0, 0.0]])
    m.centres[:] = [[0.5, 50.0]]
    m.heading[:] = [[-1.0, 0.0]]
    m.speed[:] = [1.0]
    np.testing.assert_allclose(m.next(), [[2.0, 50.0], [28.0, 50.0]])  # first member: -2 mirrored to 2
    np.testing.assert_allclose(m.centres[0], [-0.5, 50.0])  # outside the arena, left there
    np.testing.assert_allclose(m.heading[0], [1.0, 0.0])  # but the group now heads +x
    m.next()
    np.testing.assert_allclose(m.centres[0], [0.5, 50.0])


def test_a_group_that_ends_its_leg_draws_a_new_one_and_a_still_group_never_does():
    m = Li2019Mobility(np.random.default_rng(2), group_sizes=(1, 1), warmup=0)
    m.nodes[:] = 50.0  # away from the edges: no turn from a bounce
    m.leg_left[:] = [0.5, -5.0]
    m.speed[:] = [1.0, 0.0]
    m.heading[:] = [[1.0, 0.0], [1.0, 0.0]]
    m.next()
    assert 0.0 <= m.leg_left[0] < 100.0 and 0.0 <= m.speed[0] < 1.0
    assert np.hypot(*m.heading[0]) == pytest.approx(1.0) and m.heading[0, 0] != 1.0
    assert m.leg_left[1] == -5.0 and m.speed[1] == 0.0 and m.heading[1].tolist() == [1.0, 0.0]


def test_cells_truncate_like_astype_int_and_clip_into_the_grid():
    got = cells(np.array([[3.9, 0.2], [99.99, 100.0], [0.0, 57.5]]))
    assert got.tolist() == [[3, 0], [99, 99], [0, 57]]
    assert got.dtype.kind == "i"


# --- channel and handover --------------------------------------------------------------------------

def test_sinr_matrix_is_the_per_link_sinr_of_sim():
    cfg = CoverageConfig(planar_distance=True)
    rng = np.random.default_rng(0)
    uavs = np.array([[25, 25], [25, 75], [75, 25], [75, 75]])
    users = rng.integers(0, 100, (40, 2))
    users[0] = [25, 25]  # in a UAV's own cell: 0 dB path loss, about +107 dB
    shadow = rng.normal(0, 2, (40, 4))
    matrix = sinr_matrix_db(uavs, users, cfg, shadow)
    assert matrix.shape == (40, 4)
    np.testing.assert_allclose(matrix.max(1), sinr_db(uavs, users.astype(float), cfg, shadow))
    assert matrix[0, 0] > 95.0


def _matrix(*rows: tuple[float, float]) -> np.ndarray:
    return np.array(rows, dtype=float)


def test_handover_waits_three_steps_of_the_same_better_uav():
    ho = Handover()
    serving = ho.reset(_matrix((10.0, 5.0), (20.0, 1.0)))
    assert ho.current_bs.tolist() == [0, 0] and serving.tolist() == [10.0, 20.0]
    better = _matrix((10.0, 13.0), (20.0, 1.0))  # user 0: UAV 1 is 3 dB better
    for _ in range(2):  # buffer still holds the reset's best (UAV 0)
        reported, _ = ho.update(better)
        assert ho.current_bs.tolist() == [0, 0] and reported.tolist() == [10.0, 20.0]
    reported, _ = ho.update(better)  # UAV 1 best in all 3 buffered steps: hand over
    assert ho.current_bs.tolist() == [1, 0]
    assert reported.tolist() == [10.0, 20.0]  # reported from the pre-handover server
    reported, _ = ho.update(better)
    assert reported.tolist() == [13.0, 20.0]


def test_handover_restarts_when_the_best_uav_changes_in_between():
    ho = Handover()
    ho.reset(_matrix((10.0, 5.0)))
    better, worse = _matrix((10.0, 13.0)), _matrix((10.0, 5.0))
    for sinr in (better, worse, better, better):
        ho.update(sinr)
        assert ho.current_bs.tolist() == [0]
    ho.update(better)
    assert ho.current_bs.tolist() == [1]


@pytest.mark.parametrize(("margin", "hands_over"), [(1.0, False), (1.5, True)])
def test_handover_needs_more_than_one_db_in_the_triggering_step(margin, hands_over):
    ho = Handover()
    ho.reset(_matrix((10.0, 5.0)))
    for _ in range(2):
        ho.update(_matrix((10.0, 20.0)))
    ho.update(_matrix((10.0, 10.0 + margin)))
    assert ho.current_bs.tolist() == ([1] if hands_over else [0])


def test_new_outages_count_only_users_entering_outage():
    ho = Handover()
    ho.reset(_matrix((5.0, -20.0), (-3.0, -20.0)))  # user 1 starts in outage
    counts = [ho.update(_matrix((s, -20.0), (-3.0, -20.0)))[1] for s in (-1.0, -2.0, 3.0, 0.0, 0.0, -0.5)]
    assert counts == [1, 0, 0, 1, 0, 0]  # 0 dB is outage (inclusive); user 1 staying out never counts
    assert ho.in_outage.tolist() == [True, True]


def test_outage_uses_the_pre_handover_server():
    ho = Handover()
    ho.reset(_matrix((5.0, 1.0)))
    counts = [ho.update(_matrix(sinr))[1] for sinr in [(-2.0, 10.0)] * 4 + [(10.0, -2.0)]]
    # Out under UAV 0 from step 1 (counted once); the handover at step 3 ends it from step 4 on;
    # at step 5 the new server, UAV 1, drops to -2 dB: a new outage.
    assert counts == [1, 0, 0, 0, 1]
    ho.reset(_matrix((5.0, 1.0)))
    [ho.update(_matrix((-2.0, 10.0))) for _ in range(2)]
    reported, _ = ho.update(_matrix((-1.0, 10.0)))
    assert ho.current_bs.tolist() == [1] and reported.tolist() == [-1.0] and ho.in_outage.tolist() == [True]


def test_association_maps_use_the_post_handover_server():
    ho = Handover()
    user_cells = np.array([[3, 4], [3, 4], [7, 1]])
    ho.reset(_matrix((10.0, 5.0), (10.0, 5.0), (1.0, 9.0)))
    for _ in range(3):
        ho.update(_matrix((10.0, 5.0), (10.0, 15.0), (1.0, 9.0)))
    maps = ho.association_maps(user_cells, 2, 10)
    assert maps.shape == (2, 10, 10)
    assert maps[0, 3, 4] == 1 and maps[1, 3, 4] == 1 and maps[1, 7, 1] == 1 and maps.sum() == 3


# --- observation, rewards, baseline ----------------------------------------------------------------

def test_observation_channels_count_uavs_and_served_users():
    cfg = CoverageConfig(planar_distance=True)
    rng = np.random.default_rng(7)
    uavs = np.array([[25, 25], [25, 25], [75, 25], [75, 75]])  # two UAVs on one cell: counted twice
    users = cells(Li2019Mobility(rng).next())
    users[:3] = [10, 10]
    ho = Handover()
    ho.reset(sinr_matrix_db(uavs, users, cfg, rng.normal(0, 2, (40, 4))))
    state = observation(uavs, ho.association_maps(users, 4, 100), 100)
    assert state.shape == (5, 100, 100) and state.dtype == np.float32
    assert state[0].sum() == 4 and state[0, 25, 25] == 2 and state[0, 75, 75] == 1
    assert state[1:].sum() == 40 and state[1:, 10, 10].sum() == 3  # raw counts, not 0/1
    for b in range(4):
        assert state[1 + b].sum() == (ho.current_bs == b).sum()


def test_rewards_on_numbers():
    assert li2019_reward(10.0, 2, 40) == pytest.approx(0.5 - 0.05)
    assert li2019_reward(-30.0, 10, 40) == -1.0
    assert li2019_reward(50.0, 0, 40) == pytest.approx(2.5)  # no upper clip
    assert fork_reward(20.0) == pytest.approx(0.5)
    assert fork_reward(-60.0) == -1.0
    assert fork_reward(80.0) == pytest.approx(2.0)


def test_gradient_moves_toward_the_worst_half_plane():
    users = np.array([[60, 50], [40, 50], [50, 60], [50, 40]])
    uav = np.array([[50, 50]])
    # Half-plane means: x> {0} = 0, x<= {20, 10, 10}, y> {10}, y<= {0, 20, 10}: +x is worst.
    assert gradient_moves(uav, users, np.array([0.0, 20.0, 10.0, 10.0])).tolist() == [PX]
    # x> {30}, x<= {0, 30, 10} = 13.3, y> {30}, y<= {30, 0, 10} = 13.3, tie between -x and -y: -x first.
    assert gradient_moves(uav, users, np.array([30.0, 0.0, 30.0, 10.0])).tolist() == [MX]
    # x> {20}, x<= {20, 20, -5} = 11.7, y> {20}, y<= {20, 20, -5} = 11.7: tie again, -x first.
    assert gradient_moves(uav, users, np.array([20.0, 20.0, 20.0, -5.0])).tolist() == [MX]
    # Only y> is low: +y.
    assert gradient_moves(uav, users, np.array([20.0, 20.0, -5.0, 20.0])).tolist() == [PY]
    # Users on the UAV's own row/column fall in the <= half-planes: all SINR equal -> tie -> +x.
    assert gradient_moves(uav, users, np.full(4, 7.0)).tolist() == [PX]


def test_gradient_moves_skip_empty_half_planes_quietly_and_never_stay():
    users = np.array([[10, 10], [20, 30], [40, 20]])
    sinr = np.array([5.0, -1.0, 3.0])
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        # At (99, 99): x> and y> are empty (NaN); x<= and y<= hold everyone, tie -> -x.
        assert gradient_moves(np.array([[99, 99]]), users, sinr).tolist() == [MX]
        # At (3, 3): x<= and y<= are empty; +x first.
        assert gradient_moves(np.array([[3, 3]]), users, sinr).tolist() == [PX]
    rng = np.random.default_rng(0)
    for _ in range(50):
        got = gradient_moves(rng.integers(3, 100, (4, 2)), rng.integers(0, 100, (40, 2)), rng.normal(5, 10, 40))
        assert got.shape == (4,) and set(got.tolist()) <= {PX, MX, PY, MY}


def test_gradient_moves_decide_per_uav_from_the_same_sinr():
    users = np.array([[10, 50], [90, 50]])
    sinr = np.array([-5.0, 20.0])
    uavs = np.array([[50, 50], [95, 50], [5, 50]])
    # (50,50): x> {20}, x<= {-5} -> -x. (95,50): x> empty, x<= both 7.5, y> empty, y<= 7.5 -> -x.
    # (5,50): x> both 7.5, x<= empty, y> empty, y<= 7.5 -> +x.
    assert gradient_moves(uavs, users, sinr).tolist() == [MX, MX, PX]


def test_a_copied_handover_gives_the_baselines_virtual_step():
    cfg = CoverageConfig(planar_distance=True)
    rng = np.random.default_rng(11)
    mobility = Li2019Mobility(rng)
    uavs = np.array([[25, 25], [25, 75], [75, 25], [75, 75]])
    users = cells(mobility.next())
    ho = Handover()
    ho.reset(sinr_matrix_db(uavs, users, cfg, rng.normal(0, 2, (40, 4))))
    state = (ho.current_bs.copy(), ho.buffer.copy(), ho.in_outage.copy())
    virtual = copy.deepcopy(ho)
    nxt = cells(mobility.next())
    reported, _ = virtual.update(sinr_matrix_db(uavs, nxt, cfg, rng.normal(0, 2, (40, 4))))
    moves = gradient_moves(uavs, nxt, reported)
    assert set(moves.tolist()) <= {PX, MX, PY, MY}
    for before, after in zip(state, (ho.current_bs, ho.buffer, ho.in_outage)):
        np.testing.assert_array_equal(before, after)  # the real association is untouched
