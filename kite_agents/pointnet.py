"""The point-cloud encoder shared by the KITE policy and the baselines.

PointNet: a shared MLP per point on ``(p - c) / CLOUD_SCALE`` and the point's part flags,
max-pooled; ``c`` is the centroid of the cloud's real points (world frame, m), returned
beside the feature so heads can predict world positions as offsets from it.
"""

from __future__ import annotations

import numpy as np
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


def subsample(features: torch.Tensor, size: int, generator: torch.Generator, flagged_first: bool) -> torch.Tensor:
    """(B, size) indices into each of B clouds (``features`` (B, N, F), column 0 real
    points, column 1 the first part flag) for a training step: drawn at random with
    replacement, or with ``flagged_first`` every point of the first flagged part first (the
    next key, the pump head) and the rest at random without replacement (``size`` <= N).
    KeyboardPress's next key is a median 8 points of 512, so a random 256 holds about 4 of
    them, and a centroid read from them wanders by millimetres from one draw to the next on
    a key 15 mm across."""
    batch, n = features.shape[:2]
    if not flagged_first:
        return torch.randint(0, n, (batch, size), generator=generator)
    flagged = (features[..., 0] * features[..., 1] > 0).float() if features.shape[-1] > 1 else 0.0
    keys = torch.rand(batch, n, generator=generator) + flagged
    return keys.topk(min(size, n), dim=1).indices


def pick_points(features: np.ndarray, size: int, rng: np.random.Generator, flagged_first: bool) -> np.ndarray:
    """(min(size, N),) distinct indices into one cloud (``features`` (N, F)) for a run-time
    query: at random, or with ``flagged_first`` the first flagged part's points first (as
    :func:`subsample` draws them in training)."""
    n = len(features)
    if not flagged_first:
        return rng.choice(n, size=min(size, n), replace=False)
    flagged = features[:, 0] * features[:, 1] > 0 if features.shape[-1] > 1 else np.zeros(n, bool)
    return np.argsort(-(rng.random(n) + flagged), kind="stable")[:min(size, n)]
