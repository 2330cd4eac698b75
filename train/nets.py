"""Small networks shared by the learners."""

from __future__ import annotations

from torch import nn


def mlp(n_in: int, n_out: int, hidden: tuple[int, ...], head: nn.Module | None = None,
        activation: type[nn.Module] = nn.ReLU) -> nn.Sequential:
    """Flatten, hidden layers with ``activation``, then a linear output to ``n_out`` (or ``head``, given its width)."""
    layers: list[nn.Module] = [nn.Flatten()]
    for width in hidden:
        layers += [nn.Linear(n_in, width), activation()]
        n_in = width
    layers.append(head if head is not None else nn.Linear(n_in, n_out))
    return nn.Sequential(*layers)
