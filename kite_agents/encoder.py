"""Contact encoder E (patches -> intent z) and its readout R (z -> patches).

E is a Deep Sets network: one MLP per patch, masked mean and max pooling over the
present patches, one MLP after. Pooling makes it invariant to the order of the patches,
and patches (see :mod:`kite_agents.canonical`) make it indifferent to how many raw
contact points produced them. R, trained jointly with E, reads the patches back out of z;
the FK refinement of :mod:`kite_agents.refine` uses R(z) as the contacts to realise, so
the decoder side still sees only the joint state and the intent.
"""

from __future__ import annotations

import itertools

import torch
from torch import nn

from kite_agents.canonical import MAX_PATCHES, PATCH_DIM

INTENT_DIM = 64
WORKSPACE_CENTRE = (0.0, 0.0, 0.1)  # m, world frame: the table centre, 10 cm up
WORKSPACE_SCALE = 0.2  # m: positions are divided by this before entering a network
EXTENT_SCALE = 0.02  # m
SET_LOSS_SCALE = 0.02  # m: a 2 cm centroid error costs 1 in the set loss


def mlp(sizes: list[int], final_activation: bool = False) -> nn.Sequential:
    layers: list[nn.Module] = []
    for i, (a, b) in enumerate(zip(sizes[:-1], sizes[1:])):
        layers.append(nn.Linear(a, b))
        if i < len(sizes) - 2 or final_activation:
            layers.append(nn.ReLU())
    return nn.Sequential(*layers)


def normalise_patches(patches: torch.Tensor) -> torch.Tensor:
    """(..., K, 8) world-frame patches -> network units (positions about the workspace centre)."""
    centre = patches.new_tensor(WORKSPACE_CENTRE)
    return torch.cat([(patches[..., :3] - centre) / WORKSPACE_SCALE, patches[..., 3:6],
                      patches[..., 6:7] / EXTENT_SCALE, patches[..., 7:8]], dim=-1)


SORT_DIRECTION = (1.0, 0.37, 0.13)  # the patch order: present first, then along this world direction


def sort_patches(patches: torch.Tensor) -> torch.Tensor:
    """Patches (..., K, 8) in the canonical order: present ones first, sorted by the
    projection of their centroid on :data:`SORT_DIRECTION`, then the padding."""
    direction = patches.new_tensor(SORT_DIRECTION)
    key = (patches[..., :3] * direction).sum(-1) + 100.0 * (patches[..., 7] < 0.5)
    order = key.argsort(dim=-1)
    return torch.gather(patches, -2, order[..., None].expand(*order.shape, patches.shape[-1]))


class ContactEncoder(nn.Module):
    """E: patches (B, K, 8) -> z (B, INTENT_DIM); invariant to the order of the K rows.

    The patches are put in a canonical order (:func:`sort_patches`), so E is exactly
    permutation-invariant, and each keeps its own input slot: z keeps every patch's
    position, which a pooled set embedding blurs (a mean/max or attention-pooled Deep
    Sets encoder trained the same way reconstructed multi-patch sets to 35-50 mm, its
    slots collapsing to the patches' mean). Padding rows are zero, so cardinality only
    shows as absent slots.
    """

    def __init__(self, width: int = 256, intent_dim: int = INTENT_DIM) -> None:
        super().__init__()
        self.net = mlp([MAX_PATCHES * PATCH_DIM, width, width, intent_dim])
        # A linear path beside the MLP (and one back in R) keeps positions readable to a
        # millimetre or two: through the MLP alone R read them back to ~4 mm, coarser than
        # a key (19 mm pitch, 4 mm gaps) allows.
        self.skip = nn.Linear(MAX_PATCHES * PATCH_DIM, intent_dim)

    def forward(self, patches: torch.Tensor) -> torch.Tensor:
        ordered = sort_patches(patches)
        rows = (normalise_patches(ordered) * ordered[..., 7:8]).flatten(-2)
        return self.net(rows) + self.skip(rows)


class IntentReadout(nn.Module):
    """R: z (B, INTENT_DIM) -> patches (B, K, 8) in world units, ``present`` as a probability."""

    def __init__(self, width: int = 256, intent_dim: int = INTENT_DIM) -> None:
        super().__init__()
        self.net = mlp([intent_dim, width, width, MAX_PATCHES * PATCH_DIM])
        self.skip = nn.Linear(intent_dim, MAX_PATCHES * PATCH_DIM)

    def forward(self, z: torch.Tensor) -> torch.Tensor:
        raw = (self.net(z) + self.skip(z)).view(*z.shape[:-1], MAX_PATCHES, PATCH_DIM)
        centre = raw.new_tensor(WORKSPACE_CENTRE)
        normal = nn.functional.normalize(raw[..., 3:6], dim=-1)
        return torch.cat([raw[..., :3] * WORKSPACE_SCALE + centre, normal,
                          nn.functional.softplus(raw[..., 6:7]) * EXTENT_SCALE, torch.sigmoid(raw[..., 7:8])], dim=-1)


_PERMUTATIONS = torch.tensor(list(itertools.permutations(range(MAX_PATCHES))))  # (K!, K)


def set_loss(predicted: torch.Tensor, target: torch.Tensor, scale: float = SET_LOSS_SCALE) -> torch.Tensor:
    """Mean over the batch of the best-matching assignment's loss between two patch sets.

    Per matched pair: squared centroid error in units of ``scale`` (m), 0.1 x squared normal error
    and extent error for present target patches, and binary cross-entropy of ``present``.
    Exact over all K! assignments (K = 4: 24).
    """
    p = predicted[:, _PERMUTATIONS]  # (B, P, K, 8): slot order of each assignment
    t = target[:, None]
    present = t[..., 7]
    centre = ((p[..., :3] - t[..., :3]) / scale).pow(2).sum(-1)
    normal = (p[..., 3:6] - t[..., 3:6]).pow(2).sum(-1)
    extent = ((p[..., 6] - t[..., 6]) / EXTENT_SCALE).pow(2)
    prob = p[..., 7].clamp(1e-5, 1 - 1e-5)
    bce = -(present * prob.log() + (1 - present) * (1 - prob).log())
    cost = (present * (centre + 0.1 * normal + 0.1 * extent) + 0.1 * bce).sum(-1)  # (B, P)
    return cost.min(dim=1).values.mean()


def patch_error_mm(predicted: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """(B,) mean centroid distance (mm) of present target patches to their best-matching slots."""
    p = predicted[:, _PERMUTATIONS]
    t = target[:, None]
    present = t[..., 7]
    dist = (p[..., :3] - t[..., :3]).norm(dim=-1) * present
    best = dist.sum(-1).min(dim=1).values
    return 1000.0 * best / present[:, 0].sum(-1).clamp(min=1.0)
