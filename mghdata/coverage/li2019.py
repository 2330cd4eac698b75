"""The mechanics of Li et al.'s original UAV coverage code, piece by piece, for the ``li2019`` preset (issue 27).

Each piece follows github.com/ruihuili/DRL_UAV_CellularNet at ``b8e960c`` (``mobile_env.py``,
``channel.py``, ``ue_mobility.py``, ``gradient.py``; Python 2); the docstrings cite file:line
there, and ``docs/coverage-li2019.md`` quotes the code. Where :mod:`mghdata.coverage.sim`
deliberately differs (3-D distance, 1-cell steps, best-link association, a mobility trace drawn
per episode), these pieces do what the original does instead, bugs included:

* users: one RPGM generator that keeps running across resets (:class:`Li2019Mobility`),
  truncated to integer cells (:func:`cells`);
* UAVs: 2-cell moves inside strict bounds, frozen near one another (:func:`li2019_moves`);
* association: handover with a 3-step time-to-trigger and 1 dB hysteresis; reward and outage
  use the serving UAV before this step's handover (:class:`Handover`);
* the gradient baseline (:func:`gradient_moves`), the rewards and the (n_uavs + 1, N, N) observation.

Randomness comes from a numpy ``Generator`` (the original used the unseeded global RNG), so
runs are reproducible but never bit-identical to the original's.
"""

from __future__ import annotations

import numpy as np

FIRST_AGGREGATING_STEPS = 200
"""RPGM starts with 200 aggregating steps (ue_mobility.py:444), all used up by the warm-up."""
DEAGGREGATING_STEPS = 100
"""Then de-aggregating phases of 100 steps (ue_mobility.py:467) ..."""
AGGREGATING_STEPS = 10
"""... alternating with aggregating phases of 10 (ue_mobility.py:481)."""
WARMUP_STEPS = 200
"""Generator steps the env runs at construction (mobile_env.py:76-78); never repeated at reset."""
NODE_SPEED = 1.0
"""Each user's own random-walk step, cells (ue_mobility.py:430 overwrites the velocity argument)."""

ORIGINAL_TO_OURS = np.array([1, 2, 3, 4, 0])
"""Original move id (0 +x, 1 -x, 2 +y, 3 -y, 4 stay; ue_mobility.py:217-233) -> ours (sim.MOVES order)."""
OURS_TO_ORIGINAL = np.array([4, 0, 1, 2, 3])
"""Our move id (0 stay, 1 +x, 2 -x, 3 +y, 4 -y) -> the original's."""
_STEPS = np.array([[0, 0], [1, 0], [-1, 0], [0, 1], [0, -1]])  # = sim.MOVES, our order


# --- user mobility ---------------------------------------------------------------------------------

def reflect_edges(points: np.ndarray, group_of: np.ndarray, heading: np.ndarray, size: float) -> None:
    """Mirror users off the arena edges and turn their groups, in place (ue_mobility.py:483-499).

    Edges are handled in the original's order x < 0, x > size, y < 0, y > size. A group's
    heading component for that axis flips once per edge if ANY of its members crossed it
    (so two members on opposite edges flip it twice). The group centre itself is never
    reflected and may sit outside the arena. (The original also flips the users' own walk
    headings, which is moot: they are redrawn right after, ue_mobility.py:502-504.)
    """
    for axis in (0, 1):
        for low in (True, False):
            crossed = points[:, axis] < 0 if low else points[:, axis] > size
            if crossed.any():
                points[crossed, axis] = -points[crossed, axis] if low else 2 * size - points[crossed, axis]
                heading[np.unique(group_of[crossed]), axis] *= -1


class Li2019Mobility:
    """The original's Reference Point Group Mobility generator (``reference_point_group``, ue_mobility.py:402-517).

    Users start uniform over the arena (not near their group, ue_mobility.py:428-429); each
    step every user takes a unit random walk plus its group's displacement, plus a pull of
    ``aggregation`` cells toward the group centre while aggregating (ue_mobility.py:449-481).
    Group centres fly straight legs of U(0, size) cells at U(group_speed) cells/step
    (ue_mobility.py:436-442, 507-515). One generator lives as long as the env: the env calls
    :meth:`next` once at reset and once per step, so the movement continues across episodes
    (mobile_env.py:122, 151). ``warmup`` steps run at construction (mobile_env.py:76-78).
    """

    def __init__(self, rng: np.random.Generator, group_sizes: tuple[int, ...] = (10, 10, 10, 10),
                 size: float = 100.0, group_speed: tuple[float, float] = (0.0, 1.0), aggregation: float = 0.8,
                 warmup: int = WARMUP_STEPS) -> None:
        self.rng = rng
        self.size = float(size)
        self.group_speed = group_speed
        self.aggregation = aggregation
        self.group_of = np.repeat(np.arange(len(group_sizes)), group_sizes)
        n, g = len(self.group_of), len(group_sizes)
        # Draws in the original's order (ue_mobility.py:428-440): x, y, theta, g_x, g_y, g_fl, g_velocity, g_theta.
        self.nodes = np.stack([self._uniform(0, self.size, n), self._uniform(0, self.size, n)], -1)
        self._walk = self._unit(self._uniform(0, 2 * np.pi, n))
        self.centres = np.stack([self._uniform(0, self.size, g), self._uniform(0, self.size, g)], -1)
        self.leg_left = self._uniform(0, self.size, g)
        self.speed = self._uniform(*group_speed, g)
        self.heading = self._unit(self._uniform(0, 2 * np.pi, g))
        self._aggregating = FIRST_AGGREGATING_STEPS
        self._deaggregating = DEAGGREGATING_STEPS
        for _ in range(warmup):
            self.next()

    @property
    def n_users(self) -> int:
        return len(self.group_of)

    @property
    def aggregating(self) -> bool:
        """Whether the next :meth:`next` call is an aggregating step (pulls users to their centres)."""
        return self._aggregating > 0

    def next(self) -> np.ndarray:
        """Advance one step; user positions (n_users, 2) in cells, floats in [0, size] (ue_mobility.py:447-517)."""
        self.nodes += NODE_SPEED * self._walk
        group_step = self.speed[:, None] * self.heading
        self.centres += group_step
        if self._aggregating:
            to_centre = self.centres[self.group_of] - self.nodes  # moved centre vs walked users (ue_mobility.py:461)
            pull = self.aggregation * self._unit(np.arctan2(to_centre[:, 1], to_centre[:, 0]))
            self.nodes += group_step[self.group_of] + pull
            self._aggregating -= 1
            if self._aggregating == 0:
                self._deaggregating = DEAGGREGATING_STEPS
        else:
            self.nodes += group_step[self.group_of]
            self._deaggregating -= 1
            if self._deaggregating == 0:
                self._aggregating = AGGREGATING_STEPS
        reflect_edges(self.nodes, self.group_of, self.heading, self.size)
        self._walk = self._unit(self._uniform(0, 2 * np.pi, self.n_users))
        self.leg_left -= self.speed
        arrived = np.flatnonzero((self.speed > 0) & (self.leg_left <= 0))
        if arrived.size:
            self.heading[arrived] = self._unit(self._uniform(0, 2 * np.pi, arrived.size))
            self.leg_left[arrived] = self._uniform(0, self.size, arrived.size)
            self.speed[arrived] = self._uniform(*self.group_speed, arrived.size)
        return self.nodes.copy()

    def trace(self, steps: int) -> np.ndarray:
        """The next ``steps`` positions, (steps, n_users, 2): a fixed test trace, e.g. from ``default_rng(seed)``.

        Stands in for the original's ``ue_trace_10k.npy`` (mobile_env.py:84-87), whose contents are lost.
        """
        return np.stack([self.next() for _ in range(steps)]) if steps else np.zeros((0, self.n_users, 2))

    def _uniform(self, low: float, high: float, n: int) -> np.ndarray:
        return self.rng.random(n) * (high - low) + low  # the original's U() (ue_mobility.py:402)

    @staticmethod
    def _unit(angle: np.ndarray) -> np.ndarray:
        return np.stack([np.cos(angle), np.sin(angle)], -1)


def cells(positions: np.ndarray, grid_size: int = 100) -> np.ndarray:
    """Float positions -> integer cells by truncation, as ``.astype(int)`` (mobile_env.py:154).

    Clipped into the grid: the original has no guard, and a user at exactly ``grid_size``
    would index past the maps (ue_mobility.py:185, channel.py:406).
    """
    return np.clip(np.asarray(positions).astype(np.int64), 0, grid_size - 1)


# --- UAV moves -------------------------------------------------------------------------------------

def li2019_moves(uavs: np.ndarray, moves: np.ndarray, grid_size: int = 100, step_cells: int = 2,
                 freeze_cells: float = 4.0) -> np.ndarray:
    """New UAV cells after per-UAV moves, as the original's ``BS_move`` (ue_mobility.py:190-265).

    ``moves`` are in OUR id order (``sim.MOVES``: 0 stay, 1 +x, 2 -x, 3 +y, 4 -y); the original's
    are 0 +x, 1 -x, 2 +y, 3 -y, 4 stay (see :data:`ORIGINAL_TO_OURS`). Batched like
    ``sim.apply_moves``: ``uavs`` (n_uavs, 2) and ``moves`` (..., n_uavs) give (..., n_uavs, 2).

    * Bounds: a move is dropped unless the new coordinate stays strictly inside the original's
      1-based bounds, ``1 < c < grid_size`` (ue_mobility.py:217-231, bounds [1, grid_n] from
      mobile_env.py:44-45). Cells are kept as the original's integers, which index the grid
      directly (0-based), so from the starts 25/75 with 2-cell steps the reachable cells are
      3..99; cells 0-1 are never reached and every reachable cell is a valid grid index.
    * Freeze: UAV i's move is cancelled if its CURRENT (pre-move) cell is within ``freeze_cells``
      (<=, Euclidean) of any other UAV, the UAVs j < i already moved this step (the original updates
      one array in place; ue_mobility.py:252-262, threshold MIN_BS_DIST + BS_STEP = 4 from
      mobile_env.py:156). The candidate cell is never checked, so a UAV may move into the zone,
      and a pair that gets that close stays frozen for the rest of the episode.
    """
    moves = np.asarray(moves)
    new = np.broadcast_to(np.asarray(uavs, dtype=np.int64), (*moves.shape, 2)).copy()
    n_uavs = moves.shape[-1]
    for i in range(n_uavs):
        step = _STEPS[moves[..., i]] * step_cells
        target = new[..., i, :] + step
        inside = np.all((step == 0) | ((target > 1) & (target < grid_size)), axis=-1)
        if n_uavs > 1:
            gap = np.linalg.norm(np.delete(new, i, axis=-2) - new[..., i, None, :], axis=-1).min(-1)
            inside &= gap > freeze_cells
        new[..., i, :] = np.where(inside[..., None], target, new[..., i, :])
    return new


# --- channel and association -----------------------------------------------------------------------

class Handover:
    """User-UAV association with the original's time-to-trigger and hysteresis (channel.py:92-93, 113-216).

    ``current_bs`` (n_users,) is each user's serving UAV; ``buffer`` holds the best-UAV vectors
    of the last ``depth`` steps (a FIFO); ``in_outage`` marks users in outage at the last step.
    """

    def __init__(self, depth: int = 3, threshold_db: float = 1.0, outage_db: float = 0.0) -> None:
        self.depth = depth
        """hoBufDepth = 3 (channel.py:81)."""
        self.threshold_db = threshold_db
        """hoThresh_db = 1, strict > (channel.py:82, 159)."""
        self.outage_db = outage_db
        """OUT_THRESH = 0, inclusive <= (channel.py:7, 170)."""
        self.current_bs = np.zeros(0, dtype=np.int64)
        self.buffer = np.zeros((0, 0), dtype=np.int64)
        self.in_outage = np.zeros(0, dtype=bool)

    def reset(self, sinr_matrix: np.ndarray) -> np.ndarray:
        """Serve every user from its best UAV now; returns that SINR (n_users,) (channel.py:113-124)."""
        sinr_matrix = np.asarray(sinr_matrix)
        self.current_bs = sinr_matrix.argmax(1)
        self.buffer = self.current_bs[None].copy()
        serving = sinr_matrix.max(1)
        self.in_outage = serving <= self.outage_db
        return serving

    def update(self, sinr_matrix: np.ndarray) -> tuple[np.ndarray, int]:
        """One step (``UpdateDroneNet``, channel.py:138-174): (reported SINR (n_users,), new outages).

        The reported SINR is the serving UAV's BEFORE this step's handover (channel.py:145-146;
        it is never recomputed). A user hands over when its best UAV was the same in all buffered
        steps (so after a reset, at step 3 at the earliest), differs from the serving one and beats
        it by more than ``threshold_db`` this step. New outages count users at or below
        ``outage_db`` (on the reported SINR) that were not in outage at the previous step.
        """
        sinr_matrix = np.asarray(sinr_matrix)
        reported = sinr_matrix[np.arange(len(self.current_bs)), self.current_bs]
        best = sinr_matrix.argmax(1)
        if len(self.buffer) < self.depth:
            self.buffer = np.concatenate([self.buffer, best[None]])
        else:
            self.buffer = np.concatenate([self.buffer[1:], best[None]])
        held = np.all(self.buffer == self.buffer[0], axis=0)
        hand_over = held & (self.buffer[-1] != self.current_bs) & (sinr_matrix.max(1) - reported > self.threshold_db)
        self.current_bs = np.where(hand_over, self.buffer[-1], self.current_bs)
        out = reported <= self.outage_db
        new_outages = int((out & ~self.in_outage).sum())
        self.in_outage = out
        return reported, new_outages

    def association_maps(self, user_cells: np.ndarray, n_uavs: int, grid: int) -> np.ndarray:
        """Users per cell per serving UAV (after this step's handover): (n_uavs, N, N) counts (channel.py:401-409)."""
        maps = np.zeros((n_uavs, grid, grid), dtype=np.float32)
        user_cells = np.asarray(user_cells, dtype=np.int64)
        np.add.at(maps, (self.current_bs, user_cells[:, 0], user_cells[:, 1]), 1.0)
        return maps


# --- baseline, reward, observation -----------------------------------------------------------------

def gradient_moves(uavs: np.ndarray, next_user_cells: np.ndarray, reported_sinr_at_next: np.ndarray) -> np.ndarray:
    """The original's gradient baseline (``Choose_Act_Gradient``, gradient.py:14-37): move ids, OUR order.

    Per UAV, the mean SINR (dB) of ALL users in each half-plane of its current cell, x >, x <=,
    y >, y <= (gradient.py:28-31), and a move toward the lowest (``nanargmin``, gradient.py:32):
    an empty half-plane is skipped, ties go to the first of +x, -x, +y, -y, and it never stays.
    The caller supplies the users' next cells and their serving-UAV SINR there with the UAVs
    unmoved: the original steps a copy of the env with all UAVs staying (gradient.py:15-22), which
    also runs a handover step (a copied :class:`Handover`) on fresh shadowing.
    """
    uavs = np.asarray(uavs)
    users = np.asarray(next_user_cells)
    sinr = np.asarray(reported_sinr_at_next, dtype=np.float64)
    ux, uy = users[None, :, 0], users[None, :, 1]
    bx, by = uavs[:, 0, None], uavs[:, 1, None]
    halves = np.stack([ux > bx, ux <= bx, uy > by, uy <= by], axis=1)  # (n_uavs, 4, n_users), original order
    count = halves.sum(-1)
    mean = np.full(count.shape, np.nan)
    np.divide((halves * sinr).sum(-1), count, out=mean, where=count > 0)
    return ORIGINAL_TO_OURS[np.nanargmin(mean, axis=1)]


def li2019_reward(mean_sinr_db: float, new_outages: int, n_users: int) -> float:
    """``max(meanSINR/20 - newOutages/nUsers, -1)``, clipped below only (mobile_env.py:162-166, 188)."""
    return max(float(mean_sinr_db) / 20.0 - new_outages / n_users, -1.0)


def fork_reward(mean_sinr_db: float) -> float:
    """``max(meanSINR/40, -1)``: the dissertation's fork (SamKnightGit py3, mobile_env_original.py:174-178, 204-207)."""
    return max(float(mean_sinr_db) / 40.0, -1.0)


def observation(uav_cells: np.ndarray, assoc_maps: np.ndarray, grid: int) -> np.ndarray:
    """The original's state, float32 (n_uavs + 1, N, N) (mobile_env.py:106, 159, 168-169).

    Channel 0 counts UAVs per cell (all UAVs share it); channel 1 + b counts the users served
    by UAV b (:meth:`Handover.association_maps`). Raw counts, not normalised, as the original;
    a learner may want to scale them (several users can share a cell).
    """
    uav_cells = np.asarray(uav_cells, dtype=np.int64)
    state = np.zeros((len(uav_cells) + 1, grid, grid), dtype=np.float32)
    np.add.at(state[0], (uav_cells[:, 0], uav_cells[:, 1]), 1.0)
    state[1:] = assoc_maps
    return state
