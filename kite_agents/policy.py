"""Intent policy pi: (object point cloud with part flags, z_{t-1}) -> z_t. No proprioception.

A PointNet feature of the cloud (:mod:`kite_agents.pointnet`) and the previous intent
go through an MLP that proposes K canonical patches (centroids as offsets from a
softmax-weighted mean of the cloud's points with the anchored head, from the cloud's
centroid with the pooled one; either way translation-equivariant); the frozen
contact encoder E turns them into z_t. The policy is trained by imitation in z-space
(:mod:`kite_agents.train_policy`); its patches are an internal layer, never an output.
"""

from __future__ import annotations

import torch
from torch import nn

from kite_agents.canonical import MAX_PATCHES, PATCH_DIM
from kite_agents.encoder import EXTENT_SCALE, INTENT_DIM, ContactEncoder, mlp
from kite_agents.pointnet import CLOUD_SCALE, PointCloudEncoder

OFFSET_SCALE = 2 * CLOUD_SCALE  # m: the head's unit for a patch centroid's offset from the cloud centroid


class IntentPolicy(nn.Module):
    """pi for clouds with ``num_features`` flag columns (1 + the task's parts)."""

    def __init__(self, num_features: int, width: int = 256, cloud_width: int = 128,
                 intent_dim: int = INTENT_DIM, anchored: bool = False, flagged_first: bool = False) -> None:
        super().__init__()
        self.cloud = PointCloudEncoder(num_features, cloud_width)
        self.head = mlp([cloud_width + intent_dim, width, width, MAX_PATCHES * PATCH_DIM])
        self.num_features = num_features
        self.anchored = anchored
        self.flagged_first = bool(flagged_first)  # how its clouds are subsampled (kite_agents.pointnet.subsample)
        if anchored:
            # Per point and patch slot, a score: each centroid is the softmax-weighted mean
            # of the cloud's points plus the head's offset, so "touch there" can point at
            # the object itself instead of regressing coordinates from a pooled feature.
            # (one layer over [point feature, context], split so the context's share is
            # computed once per cloud, not once per point)
            self.pointer_point = nn.Linear(cloud_width, 128)
            self.pointer_context = nn.Linear(cloud_width + intent_dim, 128, bias=False)
            self.pointer_out = nn.Linear(128, MAX_PATCHES)

    def patches(self, points: torch.Tensor, features: torch.Tensor, z_prev: torch.Tensor) -> torch.Tensor:
        """(B, K, 8) the patches proposed for this frame (world frame)."""
        feature, per_point, centre = self.cloud.features(points, features)
        frame = torch.cat([feature, z_prev], dim=-1)
        raw = self.head(frame).view(-1, MAX_PATCHES, PATCH_DIM)
        anchor = centre[:, None]
        if self.anchored:
            context = self.pointer_context(frame)[:, None]
            scores = self.pointer_out(torch.relu(self.pointer_point(per_point) + context))  # (B, N, K)
            scores = scores.masked_fill(features[..., :1] == 0, -1e9)
            weights = scores.softmax(dim=1)
            anchor = torch.einsum("bnk,bnd->bkd", weights, points)
        return torch.cat([anchor + OFFSET_SCALE * raw[..., :3], nn.functional.normalize(raw[..., 3:6], dim=-1),
                          nn.functional.softplus(raw[..., 6:7]) * EXTENT_SCALE, torch.sigmoid(raw[..., 7:8])], dim=-1)

    def forward(self, points: torch.Tensor, features: torch.Tensor, z_prev: torch.Tensor,
                encoder: ContactEncoder) -> torch.Tensor:
        """z_t (B, INTENT_DIM)."""
        return encoder(self.patches(points, features, z_prev))
