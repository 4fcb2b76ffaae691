"""Action decoder D_e: (q_t, z) -> q_{t+1} for one embodiment.

An MLP on the joint configuration normalised to [-1, 1] by the joint limits and the
intent z; it predicts the change of the normalised configuration, so "leave this joint
where it is" (the masked-out joints of the synthetic targets) is the zero output.
"""

from __future__ import annotations

import numpy as np
import torch
from torch import nn

from kite_agents.encoder import INTENT_DIM, mlp


class ActionDecoder(nn.Module):
    """D_e for a robot with joint limits ``limits`` (n, 2) in m / rad."""

    def __init__(self, limits: np.ndarray, width: int = 256, intent_dim: int = INTENT_DIM) -> None:
        super().__init__()
        limits = torch.as_tensor(np.asarray(limits), dtype=torch.float32)
        self.register_buffer("low", limits[:, 0].clone())
        self.register_buffer("high", limits[:, 1].clone())
        n = limits.shape[0]
        self.net = mlp([n + intent_dim, width, width, width, n])

    def normalise(self, q: torch.Tensor) -> torch.Tensor:
        return 2.0 * (q - self.low) / (self.high - self.low) - 1.0

    def denormalise(self, u: torch.Tensor) -> torch.Tensor:
        return self.low + (u + 1.0) * 0.5 * (self.high - self.low)

    def forward_normalised(self, q: torch.Tensor, z: torch.Tensor) -> torch.Tensor:
        """Next configuration in normalised units (B, n) from q (B, n) in joint units."""
        u = self.normalise(q)
        return u + self.net(torch.cat([u, z], dim=-1))

    def forward(self, q: torch.Tensor, z: torch.Tensor) -> torch.Tensor:
        """q_{t+1} (B, n) in joint units, clipped to the limits."""
        u = self.forward_normalised(q, z).clamp(-1.0, 1.0)
        return self.denormalise(u)
