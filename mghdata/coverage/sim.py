"""UAV base stations serving mobile users: the environment of Li et al. (2019), in numpy.

The dissertation (``../shared/seeds/002_…``, chapter 4) describes the model; where
it gives no number the constant comes from Li et al.'s published code
(github.com/ruihuili/DRL_UAV_CellularNet: ``mobile_env.py``, ``channel.py``,
``ue_mobility.py``). Each field of :class:`CoverageConfig` says which.

Geometry is in grid cells: a ``grid_size`` x ``grid_size`` arena of
``cell_size_m`` metre cells, UAVs on integer cells ``uav_height_m`` above the
users. Users follow Reference Point Group Mobility (one group per UAV); the
whole user trace of an episode is drawn at reset, so a planner (the greedy
baseline) can look one step ahead and a test trace is one fixed array.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass, replace
from typing import Literal

import numpy as np

from mghdata.coverage.li2019 import Handover, Li2019Mobility, cells, li2019_moves, observation

REWARDS = ("sinr", "li2019", "fork")
MOBILITIES = ("episode", "li2019")
OBSERVATIONS = ("occupancy", "association")

MOVES = np.array([[0, 0], [1, 0], [-1, 0], [0, 1], [0, -1]])
"""Per-UAV moves: stay, +x (east), -x (west), +y (north), -y (south)."""


@dataclass(frozen=True)
class CoverageConfig:
    n_uavs: int = 4
    """Li et al. main.py: 4 base stations (one per user group, dissertation §4.4)."""
    users_per_group: int = 10
    """Li et al. mobile_env.py: reference_point_group([10, 10, 10, 10]) -> 40 users."""
    grid_size: int = 100
    """Cells per side (dissertation §4.1: an N x N occupancy grid of a 100 m arena; Li et al. grid 100)."""
    cell_size_m: float = 5.0
    """Metres per cell in the path-loss distance (Li et al. channel.py gridWidth = 5)."""
    uav_height_m: float = 10.0
    """UAVs fly 10 m above the users (dissertation ch. 4; Li et al. H_BS = 10)."""
    planar_distance: bool = False
    """Li et al.'s GetDistance drops the height (a bug); True reproduces it."""
    uav_step_cells: int = 1
    """Cells a UAV moves per step: 1 in the dissertation's version, Li et al. BS_STEP = 2."""
    min_uav_separation_cells: float = 2.0
    """A move that brings two UAVs closer than this is cancelled (Li et al. MIN_BS_DIST = 2)."""
    start_cells: tuple[tuple[int, int], ...] | None = None
    """UAV start cells; None = the quarter points (Li et al. mobile_env.py xBS/yBS)."""
    group_speed: tuple[float, float] = (0.0, 1.0)
    """Group reference speed range, cells/step, drawn per leg (Li et al. velocity=(0, 1))."""
    user_speed: float = 1.0
    """Each user's own random-walk step, cells/step (Li et al. RPGM node velocity = 1)."""
    aggregation: float = 0.8
    """Pull of each user toward its group reference while aggregating, cells/step (Li et al. 0.8)."""
    aggregate_steps: int = 200
    """RPGM alternates aggregating and de-aggregating phases (Li et al.: 200 then 100)."""
    deaggregate_steps: int = 100
    preroll_steps: int = 200
    """Mobility steps run before an episode starts, so groups have formed (Li et al.: 200)."""
    path_loss_a_db: float = 38.0
    """L = a + b log10(d[m]) (dissertation eq. 4.2, 3GPP urban; Li et al. pathloss_a = 38)."""
    path_loss_b_db: float = 30.0
    """Li et al. pathloss_b = 30."""
    antenna_gain_db: float = 2.0
    """Li et al. antenna_gain = 2."""
    shadowing_std_db: float = 2.0
    """Log-normal shadow fading N(0, 2 dB), drawn per link per step (Li et al. shadowing_sd = 2)."""
    tx_power_dbm: float = 20.0
    """UAV transmit power (Li et al. P_bs_dbm = 20)."""
    noise_dbm: float = -121.0
    """Gaussian noise per channel (Li et al. noise_dbm = -121; 120 channels, reuse 1: all UAVs interfere)."""
    outage_sinr_db: float = 0.0
    """A user at or below this SINR is in outage (Li et al. OUT_THRESH = 0; dissertation §6.5)."""
    episode_steps: int = 200
    """Steps per episode (dissertation §5.4)."""
    freeze_cells: float | None = None
    """Li et al. ue_mobility.BS_move (MIN_BS_DIST + BS_STEP = 4): a UAV whose cell before the move is within this
    many cells of another's cannot move, so a pair that close stays frozen for the episode; moves stay strictly
    inside the original's bounds (:func:`mghdata.coverage.li2019.li2019_moves`). None: the move's target is
    tested against ``min_uav_separation_cells`` instead."""
    handover_steps: int = 0
    """Li et al. channel.py hoBufDepth = 3 (with hoThresh_db = 1 dB): a user changes UAV only after the same better
    one led this many steps by > 1 dB, and reports its serving UAV's SINR. 0: each user takes its best UAV every
    step."""
    integer_users: bool = False
    """Li et al. mobile_env.py: RPGM positions truncated to integer cells (``.astype(int)``)."""
    mobility: Literal[MOBILITIES] = "episode"
    """``episode``: a fresh RPGM trace per reset (aggregate/de-aggregate period); ``li2019``: the original generator
    (200 aggregating steps, then 100 de-aggregating / 10 aggregating), one per env, warmed up once, continuing
    across resets (:class:`mghdata.coverage.li2019.Li2019Mobility`)."""
    observation: Literal[OBSERVATIONS] = "occupancy"
    """``occupancy``: UAV and user grids (2, N, N), 1 where occupied; ``association``: Li et al.'s UAV counts and one
    map per UAV of the users it serves (n_uavs + 1, N, N), counts."""
    reward: Literal[REWARDS] = "sinr"
    """``sinr``: mean user SINR in dB (dissertation eq. 5.1); ``li2019``: max(meanSINR/20 - newOutages/users, -1)
    (Li et al. mobile_env.py); ``fork``: max(meanSINR/40, -1) (the dissertation's fork of the original)."""

    def __post_init__(self) -> None:
        if self.n_uavs < 1 or self.users_per_group < 1:
            raise ValueError("need at least one UAV and one user per group")
        if self.grid_size < 4:
            raise ValueError("grid_size must be at least 4 cells")
        for name, allowed in (("mobility", MOBILITIES), ("observation", OBSERVATIONS), ("reward", REWARDS)):
            if getattr(self, name) not in allowed:
                raise ValueError(f"{name} must be one of {', '.join(allowed)}, got {getattr(self, name)!r}")
        if self.start_cells is not None and len(self.start_cells) != self.n_uavs:
            raise ValueError(f"start_cells has {len(self.start_cells)} cells for {self.n_uavs} UAVs")

    @property
    def n_users(self) -> int:
        return self.n_uavs * self.users_per_group

    @classmethod
    def preset(cls, name: str, **overrides: object) -> CoverageConfig:
        """A named environment (:data:`PRESETS`) with ``overrides`` on top."""
        if name not in PRESETS:
            raise ValueError(f"unknown coverage preset {name!r}; choose from {', '.join(PRESETS)}")
        return replace(cls(**PRESETS[name]), **overrides)

    def starts(self) -> np.ndarray:
        """UAV start cells, shape (n_uavs, 2): the given ones, else spread over the quarter points."""
        if self.start_cells is not None:
            return np.array(self.start_cells, dtype=np.int64)
        q, h = self.grid_size // 4, 3 * self.grid_size // 4
        quarter = [(q, q), (q, h), (h, q), (h, h)]
        if self.n_uavs <= 4:
            return np.array(quarter[: self.n_uavs], dtype=np.int64)
        rng = np.random.default_rng(0)  # more UAVs than quarter points: fixed extra cells
        extra = rng.integers(q, h, size=(self.n_uavs - 4, 2))
        return np.concatenate([np.array(quarter), extra]).astype(np.int64)


PRESETS: dict[str, dict] = {
    "li2019": {"uav_step_cells": 2, "freeze_cells": 4.0, "handover_steps": 3, "integer_users": True,
               "mobility": "li2019", "observation": "association", "reward": "li2019", "planar_distance": True},
    "dissertation": {},
}
"""``li2019``: the original code's environment (Li et al. 2019, github.com/ruihuili/DRL_UAV_CellularNet; every
difference from the dissertation's text is one field above, docs/coverage-li2019.md quotes the code);
``dissertation``: the dissertation's text read literally (1-cell moves, best-link association, 3-D distance, a
fresh user trace per episode, two occupancy grids, reward = mean SINR in dB)."""


# --- channel ---------------------------------------------------------------------------------------

def path_loss_db(distance_m: np.ndarray, a_db: float, b_db: float) -> np.ndarray:
    """3GPP urban path loss ``a + b log10(d)``; 0 dB at d = 0 (as Li et al., for the planar mode)."""
    d = np.asarray(distance_m, dtype=np.float64)
    with np.errstate(divide="ignore"):
        return np.where(d > 0, a_db + b_db * np.log10(np.maximum(d, 1e-12)), 0.0)


def link_distance_m(uavs: np.ndarray, users: np.ndarray, cfg: CoverageConfig) -> np.ndarray:
    """Distances (..., users, uavs) in metres from users (cells, on the ground) to UAVs (cells, at height).

    ``uavs`` may carry leading batch axes (..., n_uavs, 2): the greedy planner scores many layouts at once.
    """
    planar = (users[..., :, None, :] - np.asarray(uavs, dtype=np.float64)[..., None, :, :]) * cfg.cell_size_m
    squared = (planar ** 2).sum(-1)
    if not cfg.planar_distance:
        squared = squared + cfg.uav_height_m ** 2
    return np.sqrt(squared)


def sinr_matrix_db(uavs: np.ndarray, user_cells: np.ndarray, cfg: CoverageConfig,
                   shadowing_db: np.ndarray | float = 0.0) -> np.ndarray:
    """Downlink SINR (..., n_users, n_uavs) in dB of every user from every UAV (channel.py:237-269).

    The per-link math of ``sim.sinr_db`` without its max: all other UAVs interfere (reuse 1),
    shadowing (n_users, n_uavs) is subtracted from the gain. For the original's channel use
    ``CoverageConfig(planar_distance=True)`` (its distance drops the height, channel.py:220-226);
    the other defaults are its constants.
    """
    distance = link_distance_m(uavs, np.asarray(user_cells, dtype=np.float64), cfg)
    gain_db = cfg.antenna_gain_db - path_loss_db(distance, cfg.path_loss_a_db, cfg.path_loss_b_db)
    received_mw = 10.0 ** ((cfg.tx_power_dbm + gain_db - shadowing_db) / 10.0)
    interference_mw = received_mw.sum(-1, keepdims=True) - received_mw
    return 10.0 * np.log10(received_mw / (10.0 ** (cfg.noise_dbm / 10.0) + interference_mw))


def sinr_db(uavs: np.ndarray, users: np.ndarray, cfg: CoverageConfig,
            shadowing_db: np.ndarray | float = 0.0) -> np.ndarray:
    """Downlink SINR of every user from its best UAV, in dB (dissertation eq. 4.1, P / (N + I)).

    Works on batches of UAV layouts: ``uavs`` (..., n_uavs, 2) gives (..., n_users).
    Every UAV transmits on the same channels (reuse 1), so all the others interfere.
    Users are served by the UAV with the best SINR (Li et al. also apply a handover
    hysteresis of 3 steps / 1 dB; here association follows the best link each step).
    """
    distance = link_distance_m(uavs, users, cfg)
    gain_db = cfg.antenna_gain_db - path_loss_db(distance, cfg.path_loss_a_db, cfg.path_loss_b_db)
    received_mw = 10.0 ** ((cfg.tx_power_dbm + gain_db - shadowing_db) / 10.0)
    noise_mw = 10.0 ** (cfg.noise_dbm / 10.0)
    total = received_mw.sum(-1, keepdims=True)
    sinr = received_mw / (noise_mw + total - received_mw)
    return 10.0 * np.log10(sinr.max(-1))


# --- user mobility ---------------------------------------------------------------------------------

def rpgm_trace(cfg: CoverageConfig, rng: np.random.Generator, steps: int) -> np.ndarray:
    """User positions (steps, n_users, 2) in cells, from Reference Point Group Mobility.

    As Li et al.'s ``reference_point_group`` (after Hong et al. 1999): each group's
    reference flies straight legs of random length, heading and speed; each user
    takes a unit random-walk step plus its group's motion, plus (while aggregating)
    a pull of ``aggregation`` toward the reference. Users and references bounce off
    the arena edges. ``preroll_steps`` are run first so groups have formed.
    """
    size = float(cfg.grid_size - 1)
    groups = np.repeat(np.arange(cfg.n_uavs), cfg.users_per_group)
    users = rng.uniform(0, size, (cfg.n_users, 2))
    ref = rng.uniform(0, size, (cfg.n_uavs, 2))

    def new_legs(n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        heading = rng.uniform(0, 2 * np.pi, n)
        return (np.stack([np.cos(heading), np.sin(heading)], -1), rng.uniform(0, size, n),
                rng.uniform(*cfg.group_speed, n))

    direction, leg_left, speed = new_legs(cfg.n_uavs)
    period = cfg.aggregate_steps + cfg.deaggregate_steps
    out = np.empty((steps, cfg.n_users, 2))
    for t in range(cfg.preroll_steps + steps):
        group_step = direction * speed[:, None]
        ref += group_step
        walk = rng.uniform(0, 2 * np.pi, cfg.n_users)
        users += cfg.user_speed * np.stack([np.cos(walk), np.sin(walk)], -1) + group_step[groups]
        if t % period < cfg.aggregate_steps:
            to_ref = ref[groups] - users
            norm = np.linalg.norm(to_ref, axis=-1, keepdims=True)
            users += cfg.aggregation * to_ref / np.maximum(norm, 1e-9)
        _bounce(users, size)
        direction[_bounce(ref, size)] *= -1
        leg_left -= speed
        arrived = leg_left <= 0
        if arrived.any():
            direction[arrived], leg_left[arrived], speed[arrived] = new_legs(int(arrived.sum()))
        if t >= cfg.preroll_steps:
            out[t - cfg.preroll_steps] = np.clip(users, 0, size)
    return out


def _bounce(points: np.ndarray, size: float) -> np.ndarray:
    """Reflect points off [0, size] in place; returns where they bounced (per axis)."""
    low, high = points < 0, points > size
    points[low] = -points[low]
    points[high] = 2 * size - points[high]
    return low | high


# --- the simulator ---------------------------------------------------------------------------------

def decode_joint_action(action: int | np.ndarray, n_uavs: int) -> np.ndarray:
    """Joint action index in [0, 5**n) -> per-UAV move ids; UAV i is base-5 digit i."""
    action = np.asarray(action)
    return (action[..., None] // 5 ** np.arange(n_uavs)) % 5


def encode_joint_action(moves: np.ndarray) -> np.ndarray:
    """Per-UAV move ids (..., n_uavs) -> joint action index."""
    moves = np.asarray(moves)
    return (moves * 5 ** np.arange(moves.shape[-1])).sum(-1)


def apply_moves(uavs: np.ndarray, moves: np.ndarray, cfg: CoverageConfig) -> np.ndarray:
    """New UAV cells after per-UAV moves, UAV by UAV in index order; batched over leading axes.

    ``uavs`` (n_uavs, 2) and ``moves`` (..., n_uavs) give (..., n_uavs, 2). A move
    off the arena or closer than ``min_uav_separation_cells`` to another UAV (at
    its position after its own move, if it moved earlier) is cancelled.
    """
    moves = np.asarray(moves)
    new = np.broadcast_to(uavs, (*moves.shape, 2)).copy()
    for i in range(cfg.n_uavs):
        target = new[..., i, :] + MOVES[moves[..., i]] * cfg.uav_step_cells
        valid = np.all((target >= 0) & (target < cfg.grid_size), axis=-1)
        if cfg.n_uavs > 1:
            others = np.delete(new, i, axis=-2)
            gap = np.linalg.norm(others - target[..., None, :], axis=-1).min(-1)
            valid &= gap >= cfg.min_uav_separation_cells
        new[..., i, :] = np.where(valid[..., None], target, new[..., i, :])
    return new


def move_uavs(uavs: np.ndarray, moves: np.ndarray, cfg: CoverageConfig) -> np.ndarray:
    """The configured move rule: Li et al.'s freeze (``freeze_cells``) or the target-separation rule."""
    if cfg.freeze_cells is None:
        return apply_moves(uavs, moves, cfg)
    return li2019_moves(uavs, moves, cfg.grid_size, cfg.uav_step_cells, cfg.freeze_cells)


def oracle_moves(uavs: np.ndarray, next_users: np.ndarray, cfg: CoverageConfig) -> np.ndarray:
    """The oracle: of all 5**n joint moves, the one with the best mean SINR at the users' TRUE next positions
    (on the mean channel, best-link association). It sees the future, so it is an upper reference, not a
    baseline; staying is a candidate, so it is never worse than staying on that channel."""
    moves = decode_joint_action(np.arange(5 ** cfg.n_uavs), cfg.n_uavs)
    scores = sinr_db(move_uavs(uavs, moves, cfg), next_users, cfg).mean(-1)
    return moves[int(np.argmax(scores))]


class CoverageSim:
    """One episode at a time: UAV cells, the users (a trace or Li et al.'s running generator), the association,
    and the SINR every user reports."""

    def __init__(self, cfg: CoverageConfig) -> None:
        self.cfg = cfg
        self.uavs = cfg.starts()
        self.trace: np.ndarray | None = None
        self.mobility = None
        """Li et al.'s generator (``mobility="li2019"``), made at the first reset and kept across episodes."""
        self.t = 0
        self._rng = self._virtual_rng = np.random.default_rng()
        self._positions = self._upcoming = np.zeros((cfg.n_users, 2))
        self.serving = np.zeros(cfg.n_users, dtype=np.int64)
        self.reported = np.zeros(cfg.n_users)
        self.new_outages = 0
        self._in_outage = np.zeros(cfg.n_users, dtype=bool)
        self._handover: Handover | None = None

    def reset(self, rng: np.random.Generator, trace: np.ndarray | None = None, restart: bool = False) -> None:
        """Start an episode; ``trace`` (steps+1, users, 2) fixes the users' movement (a test trace); ``restart``
        makes Li et al.'s generator anew from ``rng`` (a seeded reset), else it runs on from the last episode."""
        cfg = self.cfg
        self._rng = rng
        self._virtual_rng = np.random.default_rng(rng.integers(2**63))  # baselines' look-ahead shadowing
        self.uavs = cfg.starts()
        self.t = 0
        self.trace = trace
        if trace is None and cfg.mobility == "li2019":
            if self.mobility is None or restart:
                self.mobility = Li2019Mobility(rng, (cfg.users_per_group,) * cfg.n_uavs, cfg.grid_size,
                                               cfg.group_speed, cfg.aggregation)
            self._positions, self._upcoming = self.mobility.next(), self.mobility.next()
        elif trace is None:
            self.trace = rpgm_trace(cfg, rng, cfg.episode_steps + 1)
        matrix = self.sinr_matrix(self.uavs, self.users)
        self._handover = Handover(cfg.handover_steps, 1.0, cfg.outage_sinr_db) if cfg.handover_steps else None
        self.reported = self._handover.reset(matrix) if self._handover else matrix.max(-1)
        self.serving = self._handover.current_bs if self._handover else matrix.argmax(-1)
        self._in_outage = self.reported <= cfg.outage_sinr_db
        self.new_outages = 0

    def _cells(self, positions: np.ndarray) -> np.ndarray:
        if not self.cfg.integer_users:
            return positions
        return cells(positions, self.cfg.grid_size).astype(np.float64)

    @property
    def users(self) -> np.ndarray:
        """Where the users are now (cells; integers where ``integer_users``)."""
        return self._cells(self.trace[self.t] if self.trace is not None else self._positions)

    @property
    def next_users(self) -> np.ndarray:
        """Where the users will be after this step (the baselines' one-step look-ahead)."""
        if self.trace is None:
            return self._cells(self._upcoming)
        return self._cells(self.trace[min(self.t + 1, len(self.trace) - 1)])

    def step(self, moves: np.ndarray) -> np.ndarray:
        """Move the UAVs and the users one step; returns every user's reported SINR in dB."""
        self.uavs = move_uavs(self.uavs, np.asarray(moves), self.cfg)
        self.t += 1
        if self.trace is None:
            self._positions, self._upcoming = self._upcoming, self.mobility.next()
        return self.sinr()

    def shadowing(self, rng: np.random.Generator | None = None) -> np.ndarray | float:
        """Log-normal shadow fading per link, drawn afresh (Li et al. channel.py: i.i.d. per link per step)."""
        if self.cfg.shadowing_std_db <= 0:
            return 0.0
        return (rng or self._rng).normal(0.0, self.cfg.shadowing_std_db, (self.cfg.n_users, self.cfg.n_uavs))

    def sinr_matrix(self, uavs: np.ndarray, users: np.ndarray, rng: np.random.Generator | None = None) -> np.ndarray:
        return sinr_matrix_db(uavs, users, self.cfg, self.shadowing(rng))

    def sinr(self) -> np.ndarray:
        """Every user's SINR this step from its serving UAV (after the association step), and new outages."""
        matrix = self.sinr_matrix(self.uavs, self.users)
        if self._handover is not None:
            self.reported, self.new_outages = self._handover.update(matrix)
            self.serving = self._handover.current_bs
        else:
            self.reported, self.serving = matrix.max(-1), matrix.argmax(-1)
            out = self.reported <= self.cfg.outage_sinr_db
            self.new_outages = int((out & ~self._in_outage).sum())
            self._in_outage = out
        return self.reported

    def lookahead_sinr(self) -> np.ndarray:
        """The users' reported SINR at their next positions with every UAV staying: the original gradient
        baseline's virtual step (a copy of the env stepped with "all stay", its own shadowing draw)."""
        matrix = self.sinr_matrix(self.uavs, self.next_users, self._virtual_rng)
        if self._handover is None:
            return matrix.max(-1)
        return copy.deepcopy(self._handover).update(matrix)[0]

    def observation(self) -> np.ndarray:
        """The state: ``occupancy`` (2, N, N) or ``association`` (n_uavs + 1, N, N) (see CoverageConfig)."""
        n = self.cfg.grid_size
        cells = np.clip(np.rint(self.users).astype(np.int64), 0, n - 1)
        if self.cfg.observation == "association":
            maps = np.zeros((self.cfg.n_uavs, n, n), dtype=np.float32)
            np.add.at(maps, (self.serving, cells[:, 0], cells[:, 1]), 1.0)
            return observation(self.uavs, maps, n)
        grids = np.zeros((2, n, n), dtype=np.float32)
        grids[0, self.uavs[:, 0], self.uavs[:, 1]] = 1.0
        grids[1, cells[:, 0], cells[:, 1]] = 1.0
        return grids
