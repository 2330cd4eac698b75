"""Small networks shared by the learners."""

from __future__ import annotations

from torch import nn


def mlp(n_in: int, n_out: int, hidden: tuple[int, ...], head: nn.Module | None = None) -> nn.Sequential:
    """Flatten, ReLU hidden layers, then a linear output to ``n_out`` (or ``head``, given the last width)."""
    layers: list[nn.Module] = [nn.Flatten()]
    for width in hidden:
        layers += [nn.Linear(n_in, width), nn.ReLU()]
        n_in = width
    layers.append(head if head is not None else nn.Linear(n_in, n_out))
    return nn.Sequential(*layers)
