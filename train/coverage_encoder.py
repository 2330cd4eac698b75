"""``--encoder groups``: per-UAV features of Li et al.'s coverage state, for the discrete learners.

Li et al.'s state (``observation="association"``) is (n + 1) grids of N x N raw counts: the UAVs'
cells (one grid shared by all of them, so it does not say which UAV is which) and, per UAV, the
users it serves. A 2x100 MLP on those 50,000 counts (Table 5.1) has to learn geometry from scratch
and stays at a uniform policy in 1,000 episodes (docs/coverage-li2019.md, "Learning"). This encoder
computes, without parameters, what a UAV's move depends on, and leaves the learner to learn the move:

for each UAV slot i, which UAV it is: the one most of its served users are nearest to, each UAV
named once (the state's grids do not label the UAVs; a user is served by a near UAV, so this is
right unless UAV i serves almost no one); its cell; the offset from it to its users' centroid; its
share of the users; the offsets to the other UAVs and to the other slots' centroids (nearest first)
and those slots' shares.

Offsets are in units of ``scale`` cells (10: a 2-cell move changes one by 0.2), cells in arena widths.
An empty slot's centroid is its UAV's cell. The learner's heads share their weights over the slots
(each UAV's 5 move logits or Q terms from its own features), and the joint action's logit / Q value
is their sum (:class:`train.discrete.JointSum`).
"""

from __future__ import annotations

import torch
from torch import nn


def group_feature_size(n_uavs: int) -> int:
    """Features per UAV slot: its cell (2), offset to its users' centroid (2), share (1), offsets to the other
    UAVs (2(n-1)) and to the other slots' centroids (2(n-1)), their shares (n-1)."""
    return 5 + 5 * (n_uavs - 1)


class GroupFeatures(nn.Module):
    """(B, (n+1)·N·N) or (B, n+1, N, N) association states -> (B, n, F) per-UAV features (no parameters)."""

    def __init__(self, n_uavs: int, grid: int, scale: float = 10.0) -> None:
        super().__init__()
        self.n, self.grid, self.scale = n_uavs, grid, scale
        x, y = torch.meshgrid(torch.arange(grid), torch.arange(grid), indexing="ij")
        self.register_buffer("coords", torch.stack([x, y], -1).reshape(-1, 2).float(), persistent=False)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        n = self.n
        state = obs.reshape(len(obs), n + 1, self.grid * self.grid)
        everyone = state[:, 1:].sum(1)  # (B, cells): users per cell
        occupied = int((everyone > 0).sum(-1).max())  # at most one cell per user
        cells = everyone.topk(max(occupied, 1), -1).indices  # (B, K): every cell with a user
        users = state[:, 1:].gather(2, cells[:, None].expand(-1, n, -1))  # (B, slot, K) counts
        points = self.coords[cells]  # (B, K, 2)
        count = users.sum(-1)
        share = count / count.sum(-1, keepdim=True).clamp(min=1.0)
        uavs = self._uav_cells(state[:, 0])  # (B, n, 2), in no particular order
        nearest = ((points[:, :, None] - uavs[:, None]) ** 2).sum(-1).argmin(-1)  # (B, K)
        votes = users @ (nearest[..., None] == torch.arange(n, device=obs.device)).float()  # (B, slot, uav)
        me = uavs.gather(1, _match(votes)[..., None].expand(-1, -1, 2))  # (B, n, 2)
        centroid = torch.where(count[..., None] > 0, users @ points / count.clamp(min=1.0)[..., None], me)
        to_uavs = _nearest_first((uavs[:, None] - me[:, :, None]) / self.scale)[:, :, 1:]  # drop itself
        to_groups = (centroid[:, None] - me[:, :, None]) / self.scale  # (B, slot, slot, 2)
        others = ~torch.eye(n, dtype=torch.bool, device=obs.device)
        to_groups = to_groups[:, others].reshape(len(obs), n, n - 1, 2)
        shares = share[:, None].expand(-1, n, -1)[:, others].reshape(len(obs), n, n - 1)
        order = to_groups.norm(dim=-1).argsort(-1)
        to_groups = to_groups.gather(2, order[..., None].expand(-1, -1, -1, 2))
        return torch.cat([me / self.grid, (centroid - me) / self.scale, share[..., None], to_uavs.flatten(2),
                          to_groups.flatten(2), shares.gather(2, order)], -1)

    def _uav_cells(self, occupancy: torch.Tensor) -> torch.Tensor:
        """The n UAVs' cells from the shared count grid (a cell holding k UAVs is listed k times)."""
        left, found = occupancy.clone(), []
        for _ in range(self.n):
            index = left.argmax(-1)
            found.append(self.coords[index])
            left.scatter_add_(1, index[:, None], -torch.ones_like(index[:, None], dtype=left.dtype))
        return torch.stack(found, 1)


def _match(votes: torch.Tensor) -> torch.Tensor:
    """One UAV per slot (B, n), greedily by the most votes left, so each UAV is named once (a slot serving no one
    gets a UAV no other slot claimed)."""
    batch, n, _ = votes.shape
    left = votes.clone() + 1e-3  # a claimed row/column goes to -1; every open pair stays above it
    match = torch.zeros(batch, n, dtype=torch.long, device=votes.device)
    rows = torch.arange(batch, device=votes.device)
    for _ in range(n):
        best = left.flatten(1).argmax(-1)
        slot, uav = best // n, best % n
        match[rows, slot] = uav
        left[rows, slot, :] = -1.0
        left[rows, :, uav] = -1.0
    return match


def _nearest_first(offsets: torch.Tensor) -> torch.Tensor:
    """Sort the offsets (..., k, 2) by length along k."""
    order = offsets.norm(dim=-1).argsort(-1)
    return offsets.gather(-2, order[..., None].expand_as(offsets))


class PerUAV(nn.Module):
    """Apply one network to every UAV slot's features: (B, n, F) -> (B, n * out)."""

    def __init__(self, net: nn.Module) -> None:
        super().__init__()
        self.net = net

    def forward(self, features: torch.Tensor) -> torch.Tensor:
        return self.net(features).flatten(1)


class SumSlots(nn.Module):
    """(B, n) per-slot values -> (B, 1) their sum."""

    def forward(self, values: torch.Tensor) -> torch.Tensor:
        return values.sum(-1, keepdim=True)


class Dueling(nn.Module):
    """(B, n * (k + 1)) per-slot [value, k advantages] -> (B, n * k) Q terms ``v + a - mean(a)`` (Wang et al.
    2016)."""

    def __init__(self, n_slots: int) -> None:
        super().__init__()
        self.n = n_slots

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = x.reshape(len(x), self.n, -1)
        advantage = x[..., 1:]
        return (x[..., :1] + advantage - advantage.mean(-1, keepdim=True)).flatten(1)
