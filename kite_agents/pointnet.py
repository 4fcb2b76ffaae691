"""The point-cloud encoder shared by the KITE policy and the baselines.

PointNet: a shared MLP per point on ``(p - c) / CLOUD_SCALE`` and the point's part flags,
max-pooled; ``c`` is the centroid of the cloud's real points (world frame, m), returned
beside the feature so heads can predict world positions as offsets from it.
"""

from __future__ import annotations

import torch
from torch import nn

from kite_agents.encoder import mlp

CLOUD_SCALE = 0.1  # m


def cloud_centroid(points: torch.Tensor, features: torch.Tensor) -> torch.Tensor:
    """(B, 3) centroid of the points flagged real (``features[..., 0]``)."""
    real = features[..., :1]
    return (points * real).sum(dim=1) / real.sum(dim=1).clamp(min=1.0)


class PointCloudEncoder(nn.Module):
    """(points (B, N, 3), features (B, N, F)) -> (feature (B, width), centroid (B, 3))."""

    def __init__(self, num_features: int, width: int = 256) -> None:
        super().__init__()
        self.net = mlp([3 + num_features, 64, 128, width], final_activation=True)
        self.width = width

    def forward(self, points: torch.Tensor, features: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        pooled, _per_point, centre = self.features(points, features)
        return pooled, centre

    def features(self, points: torch.Tensor, features: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """(pooled (B, width), per point (B, N, width), centroid (B, 3)); padding rows are zero."""
        centre = cloud_centroid(points, features)
        local = (points - centre[:, None]) / CLOUD_SCALE
        h = self.net(torch.cat([local, features], dim=-1))
        h = h.masked_fill(features[..., :1] == 0, 0.0)
        return h.amax(dim=1), h, centre


def occlude(points: torch.Tensor, features: torch.Tensor, generator: torch.Generator,
            probability: float = 0.5, radius: tuple[float, float] = (0.02, 0.06)) -> tuple[torch.Tensor, torch.Tensor]:
    """Occlusion augmentation: in a ``probability`` share of the clouds, drop the points
    within a random radius of a random real point (a link in the line of sight) and refill
    the N rows by resampling the points left, as the env's cloud does."""
    batch, n, _ = points.shape
    pick = torch.randint(0, n, (batch,), generator=generator)
    centre = points[torch.arange(batch), pick]
    r = radius[0] + (radius[1] - radius[0]) * torch.rand(batch, generator=generator)
    hit = (points - centre[:, None]).norm(dim=-1) < r[:, None]
    apply = torch.rand(batch, generator=generator) < probability
    keep = ~(hit & apply[:, None])
    keep_weight = keep.float() + 1e-6
    index = torch.multinomial(keep_weight, n, replacement=True, generator=generator)
    rows = torch.arange(batch)[:, None]
    return points[rows, index], features[rows, index]
