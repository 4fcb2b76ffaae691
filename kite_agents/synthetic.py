"""Synthetic decoder training triples from an embodiment's kinematic model alone.

One triple (KITE_METHOD.md, step 4), all in one batched pass, no per-sample Python:

1. ``q_c`` uniform within the joint limits (the wrist's limits are its workspace);
2. batched FK carries the contact template to the world;
3. a contact set of 1 to 4 patches, each around a seed template point: the seeds lie on
   distinct links (70 % of first seeds on distal links), half of the later seeds are the
   candidate whose normal most opposes the first seed's (opposing pairs, a pinch), a third
   of the patches are single-point pokes, the rest gather the template points within
   1.2 cm of the seed on its link;
4. ``q_t``: ``q_c`` perturbed a little (5 % of each joint's range), a lot (25 %), or
   replaced by an independent uniform sample (far starts, like the home pose 24 cm up);
5. the mask ``m`` of joints that move any chosen point; target ``m * q_c + (1 - m) * q_t``.

Patch normals point out of the *object*, i.e. against the robot surface's outward normal,
as the env reports contacts.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from kite_agents.canonical import MAX_PATCHES, PATCH_DIM
from kite_envs.embodiments.base import Embodiment

PATCH_GATHER_RADIUS = 0.012  # m, body frame
PATCH_COUNT_PROBABILITIES = (0.3, 0.35, 0.2, 0.15)  # 1, 2, 3, 4 patches
_CANDIDATES = 24  # template points tried per later seed


@dataclass
class Triples:
    """A batch of synthetic triples (B samples, n joints, K = MAX_PATCHES)."""

    q_t: np.ndarray  # (B, n) current configuration
    patches: np.ndarray  # (B, K, 8) the contact set to realise (canonical patches)
    target: np.ndarray  # (B, n) m * q_c + (1 - m) * q_t
    mask: np.ndarray  # (B, n) bool
    q_c: np.ndarray  # (B, n) the configuration that realises the patches
    points: np.ndarray  # (B, K) seed template point of each patch (-1 for padding)


def _gather(flat: np.ndarray, index: np.ndarray, num_points: int) -> np.ndarray:
    """``values[b, index[b, ...]]`` for ``flat`` = values (B, T, 3) reshaped to (B * T, 3).

    One ``np.take`` on flat row numbers: an order of magnitude faster than NumPy's
    advanced indexing with a broadcast row index, and the same values."""
    offset = (np.arange(index.shape[0]) * num_points).reshape((-1,) + (1,) * (index.ndim - 1))
    return np.take(flat, (index + offset).ravel(), axis=0).reshape(index.shape + (3,))


def _dot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Dot product over a last axis of 3 (broadcasting): the sum written out, several
    times faster than ``(a * b).sum(-1)`` and the same to the bit."""
    return a[..., 0] * b[..., 0] + a[..., 1] * b[..., 1] + a[..., 2] * b[..., 2]


class SyntheticIntents:
    """Sampler of :class:`Triples` for one embodiment (see the module docstring)."""

    def __init__(self, embodiment: Embodiment, seed: int = 0) -> None:
        self.embodiment = embodiment
        self.rng = np.random.default_rng(seed)
        template = embodiment.template
        self.num_points = len(template)
        self.body = np.asarray(template.body_ids)
        self.distal = np.flatnonzero(np.asarray(template.distal))
        if len(self.distal) == 0:
            self.distal = np.arange(self.num_points)
        local = np.asarray(template.points)
        same_body = self.body[:, None] == self.body[None, :]
        near = same_body & (np.linalg.norm(local[:, None] - local[None], axis=-1) < PATCH_GATHER_RADIUS)
        # Sparse patch tables: row t lists the template points of the patch seeded at t.
        width = int(near.sum(axis=1).max())
        self.gather_index = np.zeros((self.num_points, width), dtype=np.int64)
        self.gather_weight = np.zeros((self.num_points, width))
        for t in range(self.num_points):
            members = np.flatnonzero(near[t])
            self.gather_index[t, :len(members)] = members
            self.gather_weight[t, :len(members)] = 1.0 / len(members)
        self.poke_index = np.zeros_like(self.gather_index)
        self.poke_index[:, 0] = np.arange(self.num_points)
        self.poke_weight = np.zeros_like(self.gather_weight)
        self.poke_weight[:, 0] = 1.0
        moves = embodiment._moves.T  # (T, n): template point t is moved by joint j
        self.gather_moves = np.stack([moves[self.gather_index[t, :int(near[t].sum())]].any(axis=0)
                                      for t in range(self.num_points)])
        self.poke_moves = moves

    def sample(self, batch: int) -> Triples:
        rng, emb, T = self.rng, self.embodiment, self.num_points
        q_c = emb.sample_q(rng, batch)
        points, normals = emb.fk(q_c)  # (B, T, 3) world
        count = rng.choice(np.arange(1, MAX_PATCHES + 1), size=batch, p=PATCH_COUNT_PROBABILITIES)

        seeds = np.empty((batch, MAX_PATCHES), dtype=np.int64)
        first_distal = rng.uniform(size=batch) < 0.7
        seeds[:, 0] = np.where(first_distal, rng.choice(self.distal, size=batch), rng.integers(T, size=batch))
        rows = np.arange(batch)
        flat_points, flat_normals = points.reshape(-1, 3), normals.reshape(-1, 3)
        first_normal = _gather(flat_normals, seeds[:, 0], T)  # (B, 3)
        for k in range(1, MAX_PATCHES):
            cand = rng.integers(T, size=(batch, _CANDIDATES))
            cand_body = np.take(self.body, cand)
            taken = np.zeros(cand.shape, dtype=bool)  # (B, C): on a link a seed already uses
            for j in range(k):
                taken |= cand_body == self.body[seeds[:, j]][:, None]
            opposing = _dot(_gather(flat_normals, cand, T), first_normal[:, None])  # cos, lower = more opposed
            want_opposed = rng.uniform(size=batch) < 0.5
            score = np.where(want_opposed[:, None], opposing, rng.uniform(size=cand.shape)) + 10.0 * taken
            seeds[:, k] = cand[rows, score.argmin(axis=1)]
        present = np.arange(MAX_PATCHES)[None] < count[:, None]  # (B, K)

        poke = rng.uniform(size=(batch, MAX_PATCHES)) < 1 / 3
        index = np.where(poke[..., None], self.poke_index[seeds], self.gather_index[seeds])  # (B, K, M)
        weight = np.where(poke[..., None], self.poke_weight[seeds], self.gather_weight[seeds]) * present[..., None]
        member_points = _gather(flat_points, index, T)  # (B, K, M, 3)
        member_normals = _gather(flat_normals, index, T)
        centre = np.einsum("bkm,bkmj->bkj", weight, member_points)  # weighted means over the members
        normal = -np.einsum("bkm,bkmj->bkj", weight, member_normals)
        normal /= np.maximum(np.linalg.norm(normal, axis=-1, keepdims=True), 1e-9)
        offset = member_points - centre[:, :, None]
        spread = np.einsum("bkm,bkm->bk", weight, _dot(offset, offset))
        patches = np.zeros((batch, MAX_PATCHES, PATCH_DIM), dtype=np.float32)
        patches[..., :3] = centre
        patches[..., 3:6] = normal
        patches[..., 6] = np.sqrt(np.maximum(spread, 0.0))
        patches[..., 7] = present
        patches[~present] = 0.0

        moved = np.where(poke[..., None], self.poke_moves[seeds], self.gather_moves[seeds])  # (B, K, n)
        mask = (moved & present[..., None]).any(axis=1)

        lo, hi = emb.joint_limits.T
        span = hi - lo
        mode = rng.uniform(size=(batch, 1))
        noise = rng.normal(size=q_c.shape) * span * np.where(mode < 0.35, 0.05, 0.25)
        q_t = np.where(mode < 0.7, q_c + noise, emb.sample_q(rng, batch))
        q_t = np.clip(q_t, lo, hi)
        target = np.where(mask, q_c, q_t)
        return Triples(q_t=q_t.astype(np.float32), patches=patches, target=target.astype(np.float32),
                       mask=mask, q_c=q_c.astype(np.float32), points=np.where(present, seeds, -1))
