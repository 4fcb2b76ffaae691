"""Canonical contacts: any contact set, of any size and density, as at most K patches.

A robot touches an object with two gripper pads (dozens of contact points each) or five
fingertips (a few points each); the raw sets differ in cardinality and density. KITE's
intent must mean "touch here, this way", never "with this many points" or "with this
link", so every set is first reduced to at most :data:`MAX_PATCHES` *patches*, each a row
of :data:`PATCH_DIM` numbers (world frame, metres)::

    [cx, cy, cz,  nx, ny, nz,  extent,  present]

``c`` is the patch centroid, ``n`` the unit mean normal pointing *out of the object* (the
direction a robot surface approaches from), ``extent`` the RMS distance of the patch's
points from ``c`` (m) and ``present`` 1 for a real patch, 0 for padding. Rows carry no
order: the encoder is permutation-invariant over them.

Clustering is single-linkage: points closer than :data:`PATCH_RADIUS`, or closer than
:data:`FACE_RADIUS` with similar normals (a box pressed by a flat pad touches at the
corners of the overlap, several cm apart, all pushing one way: one patch), belong to one
patch; when more than ``K`` clusters remain, the two with the nearest centroids are
merged until ``K`` are left.
"""

from __future__ import annotations

import numpy as np

MAX_PATCHES = 4
PATCH_DIM = 8
PATCH_RADIUS = 0.02  # m: contact points closer than this belong to one patch
FACE_RADIUS = 0.06  # m: ... and so do points this close that push the same way (a pad's corner contacts)
FACE_COSINE = 0.8


def empty_patches(batch: tuple[int, ...] = ()) -> np.ndarray:
    """All-padding patches, shape ``(*batch, MAX_PATCHES, PATCH_DIM)``."""
    return np.zeros((*batch, MAX_PATCHES, PATCH_DIM), dtype=np.float32)


def _clusters(points: np.ndarray, normals: np.ndarray, radius: float) -> list[np.ndarray]:
    """Single-linkage clusters (index arrays) of ``points`` (k, 3): linked when closer than
    ``radius``, or closer than :data:`FACE_RADIUS` with normals within 37 degrees (one face)."""
    k = len(points)
    label = np.arange(k)
    gap = np.linalg.norm(points[:, None] - points[None], axis=-1)
    close = (gap < radius) | ((gap < FACE_RADIUS) & (normals @ normals.T > FACE_COSINE))
    changed = True
    while changed:  # propagate the smallest label through the neighbour graph
        new = np.where(close, label[None, :], k).min(axis=1)
        changed = bool((new != label).any())
        label = new
    return [np.flatnonzero(label == value) for value in np.unique(label)]


def patch_row(points: np.ndarray, normals: np.ndarray) -> np.ndarray:
    """One patch (PATCH_DIM,) from its contact points (k, 3) and normals (k, 3)."""
    centre = points.mean(axis=0)
    normal = normals.sum(axis=0)
    length = np.linalg.norm(normal)
    normal = normal / length if length > 1e-9 else np.array([0.0, 0.0, 1.0])
    extent = np.sqrt(((points - centre) ** 2).sum(axis=1).mean())
    return np.concatenate([centre, normal, [extent, 1.0]]).astype(np.float32)


def canonicalize(points: np.ndarray, normals: np.ndarray, max_patches: int = MAX_PATCHES,
                 radius: float = PATCH_RADIUS) -> np.ndarray:
    """Patches (max_patches, PATCH_DIM) of a contact set.

    Args:
        points: (k, 3) contact points on the object's surface, world frame, m (k may be 0).
        normals: (k, 3) unit normals out of the object (the env's ``info["contact_normals"]``).
    """
    out = np.zeros((max_patches, PATCH_DIM), dtype=np.float32)
    points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    normals = np.asarray(normals, dtype=np.float64).reshape(-1, 3)
    if len(points) == 0:
        return out
    groups = _clusters(points, normals, radius)
    while len(groups) > max_patches:
        centres = np.array([points[g].mean(axis=0) for g in groups])
        gap = np.linalg.norm(centres[:, None] - centres[None], axis=-1)
        np.fill_diagonal(gap, np.inf)
        i, j = np.unravel_index(np.argmin(gap), gap.shape)
        groups[i] = np.concatenate([groups[i], groups[j]])
        del groups[j]
    for row, g in enumerate(groups):
        out[row] = patch_row(points[g], normals[g])
    return out


def shifted(patches: np.ndarray, distance: float) -> np.ndarray:
    """Patches moved ``distance`` m along their normals (out of the object; negative = into it)."""
    out = np.array(patches, dtype=np.float32, copy=True)
    out[..., :3] += out[..., 3:6] * np.float32(distance) * out[..., 7:8]
    return out
