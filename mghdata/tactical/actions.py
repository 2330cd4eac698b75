"""The action space of paper §4: a continuous manoeuvre and three groups of discrete tactical actions.

Every entity acts with

- ``manoeuvre`` (3,) in [-1, 1]: rate of change of speed, heading and altitude as fractions of
  the platform's limits (+heading = yaw increasing = a left turn, ENU); a ground unit uses the
  heading component to slew its turret;
- one id per tactical group, 0 meaning "nothing from this group":

  ========== ======================================================================================
  self       1 radar on, 2 radar off, 3 jammer on, 4 jammer off, 5 chaff, 6 route on, 7 route off
  fire       1 + 3 j + {0 fire radar weapon, 1 fire IR weapon, 2 track/designate}: at enemy slot j
  message    1 + i: send my designation and my track picture to friend slot i (datalink)
  ========== ======================================================================================

  Enemy slot j is the j-th entity of the other side in scenario order; friend slot i the i-th
  entity of one's own side, oneself left out.

Two layouts carry the groups to an env:

- ``single`` (the hybrid PPO of §4.2, one tactical action a step): ``Discrete(n)`` with
  ``n = 8 + 3 nE + nF``: 0 no-op, 1-7 the self actions, then the fire group, then the messages.
- ``groups`` (the four-worker PPO of §4.3, one action from each group a step):
  ``MultiDiscrete([8, 1 + 3 nE, 1 + nF])``.

The mask in the observation is flat: ``n`` entries for ``single``; for ``groups`` the three group
masks concatenated (``8 + 1 + 3 nE + 1 + nF``), each group's entry 0 always valid. Every group is
judged against the state the mask was computed on, so a step may turn the radar off and fire a
radar missile together (a launch needs the radar that was on when it was ordered). A masked
action that reaches the simulator anyway is ignored.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from gymnasium import spaces

SELF_NONE, RADAR_ON, RADAR_OFF, JAMMER_ON, JAMMER_OFF, CHAFF, ROUTE_ON, ROUTE_OFF = range(8)
N_SELF = 8
SELF_NAMES = ("none", "radar_on", "radar_off", "jammer_on", "jammer_off", "chaff", "route_on", "route_off")
FIRE_RADAR, FIRE_IR, DESIGNATE = range(3)
FIRE_NAMES = ("fire_radar", "fire_ir", "designate")
LAYOUTS = ("single", "groups")


def fire_id(kind: int | np.ndarray, enemy_slot: int | np.ndarray) -> np.ndarray:
    """Fire-group id of ``kind`` (FIRE_RADAR, FIRE_IR, DESIGNATE) at enemy slot; -1 slots give 0."""
    slot = np.asarray(enemy_slot)
    return np.where(slot >= 0, 1 + 3 * slot + np.asarray(kind), 0)


def message_id(friend_slot: int | np.ndarray) -> np.ndarray:
    slot = np.asarray(friend_slot)
    return np.where(slot >= 0, 1 + slot, 0)


@dataclass(frozen=True)
class TacticalLayout:
    """Sizes of one agent's tactical groups and the conversions between the two layouts."""

    n_enemies: int
    n_friends: int

    @property
    def group_sizes(self) -> tuple[int, int, int]:
        return N_SELF, 1 + 3 * self.n_enemies, 1 + self.n_friends

    @property
    def n_single(self) -> int:
        return N_SELF + 3 * self.n_enemies + self.n_friends

    def action_names(self) -> list[str]:
        """Names of the ``single`` layout's actions, index by index."""
        names = list(SELF_NAMES)
        names[0] = "noop"
        names += [f"{FIRE_NAMES[k]}@enemy{j}" for j in range(self.n_enemies) for k in range(3)]
        return names + [f"message@friend{i}" for i in range(self.n_friends)]

    def single_to_groups(self, action: np.ndarray) -> np.ndarray:
        """``single`` indices (...) -> group ids (..., 3)."""
        a = np.asarray(action, dtype=np.int64)
        fire_start, msg_start = N_SELF, N_SELF + 3 * self.n_enemies
        self_id = np.where(a < fire_start, a, 0)
        fire = np.where((a >= fire_start) & (a < msg_start), a - fire_start + 1, 0)
        msg = np.where(a >= msg_start, a - msg_start + 1, 0)
        return np.stack([self_id, fire, msg], -1)

    def groups_to_single(self, groups: np.ndarray, priority: tuple[int, ...] = (1, 0, 2)) -> np.ndarray:
        """Group ids (..., 3) -> one ``single`` index: the first non-zero group in ``priority``.

        The default order (fire, self, message) keeps the rule-based expert's most consequential
        choice when its several actions of a step must become one (paper §4.3 on imitation).
        """
        g = np.asarray(groups, dtype=np.int64)
        offsets = (0, N_SELF - 1, N_SELF + 3 * self.n_enemies - 1)
        out = np.zeros(g.shape[:-1], dtype=np.int64)
        for group in reversed(priority):
            out = np.where(g[..., group] > 0, g[..., group] + offsets[group], out)
        return out

    def flat_mask(self, self_mask: np.ndarray, fire_mask: np.ndarray, msg_mask: np.ndarray, layout: str) -> np.ndarray:
        """Group masks (..., 8), (..., nE, 3), (..., nF) -> the observation's flat int8 mask."""
        fire = fire_mask.reshape(*fire_mask.shape[:-2], -1)
        if layout == "single":
            parts = [self_mask, fire, msg_mask]
        else:
            ones = np.ones((*self_mask.shape[:-1], 1), dtype=bool)
            parts = [self_mask, ones, fire, ones, msg_mask]
        return np.concatenate(parts, -1).astype(np.int8)

    def single_mask(self, groups_mask: np.ndarray) -> np.ndarray:
        """A ``groups`` flat mask -> the ``single`` one (the groups' "none" entries dropped; self's 0 is the no-op)."""
        a, b, _ = self.group_sizes
        m = np.asarray(groups_mask)
        return np.concatenate([m[..., :a], m[..., a + 1:a + b], m[..., a + b + 1:]], -1)

    def split_mask(self, mask: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """A ``groups`` flat mask -> the three per-group masks (as int8, for MultiDiscrete sampling)."""
        a, b, _ = self.group_sizes
        return mask[..., :a], mask[..., a:a + b], mask[..., a + b:]

    def mask_size(self, layout: str) -> int:
        return self.n_single if layout == "single" else sum(self.group_sizes)


class HybridActionSpace(spaces.Dict):
    """``Dict(manoeuvre=Box(-1, 1, (3,)), tactical=Discrete | MultiDiscrete)``.

    ``sample(mask=obs["action_mask"])`` takes the flat mask of the observation (as PettingZoo's
    tests and users pass it) and applies it to the tactical part; the manoeuvre is unmasked.
    """

    def __init__(self, layout: TacticalLayout, kind: str = "single", seed: int | None = None) -> None:
        self.layout, self.kind = layout, kind
        tactical = spaces.Discrete(layout.n_single) if kind == "single" else spaces.MultiDiscrete(layout.group_sizes)
        super().__init__({"manoeuvre": spaces.Box(-1.0, 1.0, (3,), np.float32), "tactical": tactical}, seed=seed)

    def sample(self, mask: Any = None, probability: Any = None) -> dict[str, Any]:
        if isinstance(mask, np.ndarray):
            tactical_mask = mask.astype(np.int8)
            if self.kind == "groups":
                tactical_mask = self.layout.split_mask(tactical_mask)
            mask = {"manoeuvre": None, "tactical": tactical_mask}
        return super().sample(mask=mask, probability=probability)
