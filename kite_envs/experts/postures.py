"""Hand postures of one embodiment, from its template alone (wrist at the origin).

- ``closed``: the grasp synergy's end, fingertips drawn towards the palm (coordinate search);
- ``open``: the rest pose, fingers straight and jaws open;
- ``press_posture(clear_radius, depth)``: a pose in which one pressing face sticks out below
  every template point farther than ``clear_radius`` (horizontally) from the face's
  centre, by up to 5 cm, and below every corner of the collision geoms that far out by at
  least ``depth`` when it can. The search runs over the hand joints and, for a robot whose
  joints alone cannot make such a face (a parallel jaw's pads are wider than a key), over
  a tilt of the wrist (roll and pitch within +-0.6 rad).

Cached per embodiment (and clear radius).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from typing import Callable

import mujoco
import numpy as np

from kite_envs.embodiments.base import Embodiment
from kite_envs.experts.ik import WRIST, coordinate_search
from kite_envs.template import collision_geoms, geom_corners

PRESS_FACE = 0.001  # m: template points this close to the lowest one form the pressing face
PRESS_CLEARANCE = 0.05  # m: clearance beyond which a press posture is not improved
WRIST_TILT = 0.6  # rad: largest wrist roll/pitch a press posture may use
NARROWINGS = 5  # re-searches for a narrower face when the geoms' corners reach too far
NARROWING_STEP = 0.0005  # m: the least a re-search narrows the face by


@dataclass(frozen=True)
class HandPostures:
    """Postures of one embodiment, computed from its template alone (wrist at zero)."""

    closed: np.ndarray  # (n,) grasp synergy end
    open: np.ndarray  # (n,) pre-grasp: the rest pose, fingers straight
    grasp_centre: np.ndarray  # (3,) wrist-frame centre of the closed distal points
    approach: np.ndarray  # (3,) wrist-frame unit axis from palm points to the grasp centre
    clusters: tuple[np.ndarray, ...]  # template indices of each distal link
    palm: np.ndarray  # template indices of the hand's root body


@dataclass(frozen=True)
class PressPosture:
    """A pose with one pressing face (wrist translation zero; its rotation may tilt)."""

    q: np.ndarray  # (n,)
    face: np.ndarray  # template indices of the pressing face
    clearance: float  # m: how far everything beyond the clear radius stays above the face


def distal_clusters(embodiment: Embodiment) -> tuple[np.ndarray, ...]:
    """Template indices of each distal link (leaf body), in body order."""
    t = embodiment.template
    bodies = np.unique(t.body_ids[t.distal])
    return tuple(np.flatnonzero(t.body_ids == b) for b in bodies)


def palm_points(embodiment: Embodiment) -> np.ndarray:
    """Template indices on the hand's root body (the palm, or a gripper's housing)."""
    model = embodiment.model
    wrist = model.body("kite_wrist").id
    roots = {b for b in range(model.nbody) if model.body_parentid[b] == wrist}
    idx = np.flatnonzero(np.isin(embodiment.template.body_ids, list(roots)))
    return idx if idx.size else np.flatnonzero(~embodiment.template.distal)


def cluster_means(points: np.ndarray, clusters: tuple[np.ndarray, ...]) -> np.ndarray:
    return np.stack([points[:, c].mean(axis=1) for c in clusters], axis=1)  # (B, C, 3)


def rest_pose(embodiment: Embodiment) -> np.ndarray:
    """(n,) hand joints at zero (clipped into range), wrist at the origin, unrotated."""
    q = embodiment.clip(np.zeros(embodiment.num_joints))
    q[WRIST] = 0.0
    return q


@lru_cache(maxsize=None)
def hand_postures(embodiment: Embodiment) -> HandPostures:
    """Closed and open postures of ``embodiment`` and its distal clusters (cached)."""
    hand = np.arange(6, embodiment.num_joints)
    rest = rest_pose(embodiment)
    clusters = distal_clusters(embodiment)
    palm_idx = palm_points(embodiment)

    def curl(points: np.ndarray) -> np.ndarray:  # fingertips drawn to the palm: a power grasp
        means = cluster_means(points, clusters)
        palm = points[:, palm_idx].mean(axis=1, keepdims=True)
        return -((means - palm) ** 2).sum(axis=(1, 2))

    closed = coordinate_search(embodiment, rest, curl, hand)
    points_closed = embodiment.fk(closed[None])[0][0]
    grasp_centre = cluster_means(points_closed[None], clusters)[0].mean(axis=0)
    approach = grasp_centre - points_closed[palm_idx].mean(axis=0)
    approach /= np.linalg.norm(approach)
    return HandPostures(closed, rest.copy(), grasp_centre, approach, clusters, palm_idx)


def press_face(points: np.ndarray) -> np.ndarray:
    """(B, T) bool: the lowest points of each configuration (its pressing face)."""
    return points[:, :, 2] <= points[:, :, 2].min(axis=1, keepdims=True) + PRESS_FACE


def press_score(clear_radius: float) -> Callable[[np.ndarray], np.ndarray]:
    """Clearance of everything farther than ``clear_radius`` (horizontally) from the
    pressing face's centre above the face, capped at :data:`PRESS_CLEARANCE`; a face
    that is itself wider than the radius scores below zero."""
    def score(points: np.ndarray) -> np.ndarray:
        face = press_face(points)
        centre = (points * face[..., None]).sum(axis=1) / face.sum(axis=1, keepdims=True)
        horizontal = np.linalg.norm(points[:, :, :2] - centre[:, None, :2], axis=2)
        far_z = np.where(horizontal > clear_radius, points[:, :, 2], np.inf).min(axis=1)
        face_width = np.where(face, horizontal, 0.0).max(axis=1)
        return np.minimum(far_z - points[:, :, 2].min(axis=1), PRESS_CLEARANCE) - np.maximum(
            face_width - clear_radius, 0.0)
    return score


def corner_points(embodiment: Embodiment, q: np.ndarray) -> np.ndarray:
    """(k, 3) world-frame corners (m) of the robot's collision geoms at configuration ``q``
    (:func:`kite_envs.template.geom_corners`: what the surface template can miss)."""
    model = embodiment.model
    data = mujoco.MjData(model)
    data.qpos[:] = embodiment.full_qpos(q)
    mujoco.mj_kinematics(model, data)
    out = [geom_corners(model, g) @ data.geom_xmat[g].reshape(3, 3).T + data.geom_xpos[g]
           for g in collision_geoms(model, set(embodiment.template.body_ids.tolist()))]
    return np.concatenate(out) if out else np.zeros((0, 3))


def corner_clearance(embodiment: Embodiment, q: np.ndarray, face: np.ndarray,
                     clear_radius: float) -> tuple[float, float]:
    """(clearance, reach), m, of the collision geoms' corners at ``q`` around the pressing
    face ``face`` (template indices): how far the lowest corner farther than
    ``clear_radius`` (horizontally) from the face's centre stays above the face (inf if
    none), and how far (horizontally) the corners as low as the face reach."""
    points = embodiment.fk(q[None])[0][0]
    centre, low = points[face].mean(axis=0), points[:, 2].min()
    corners = corner_points(embodiment, q)
    horizontal = np.linalg.norm(corners[:, :2] - centre[:2], axis=1)
    beyond = corners[horizontal > clear_radius, 2]
    clearance = float(beyond.min() - low) if beyond.size else float("inf")
    level = horizontal[corners[:, 2] <= low + PRESS_FACE]
    return clearance, float(level.max()) if level.size else 0.0


@lru_cache(maxsize=None)
def press_posture(embodiment: Embodiment, clear_radius: float, depth: float = 0.0) -> PressPosture:
    """The pressing pose of ``embodiment`` for parts ``clear_radius`` (m) from their
    neighbours, to be pushed ``depth`` (m) below the neighbours' tops (cached).

    The search scores the surface template; a flat pad's template points stop short of
    its edges, so the pose found is then checked against the collision geoms' corners
    (:func:`corner_clearance`). While a corner beyond the radius would come within
    ``depth`` of the neighbours (and lower than the template's own clearance: what the
    template already shows the search has weighed), the search runs again for a face
    narrower by as much as the corners reach past the radius, at most :data:`NARROWINGS`
    times; the pose with the most clearance is kept.
    """
    radius, best = clear_radius, None
    for _ in range(NARROWINGS + 1):
        q, face, template_clearance = _press_search(embodiment, radius)
        corners, reach = corner_clearance(embodiment, q, face, clear_radius)
        posture = PressPosture(q, face, min(template_clearance, corners))
        if best is None or posture.clearance > best.clearance:
            best = posture
        if corners >= min(depth, template_clearance):
            break
        radius -= max(reach - clear_radius, NARROWING_STEP)
    return best


def _press_search(embodiment: Embodiment, clear_radius: float) -> tuple[np.ndarray, np.ndarray, float]:
    """Coordinate search of :func:`press_score` over the template: (q, face, score)."""
    score = press_score(clear_radius)
    hand = np.arange(6, embodiment.num_joints)
    q = coordinate_search(embodiment, rest_pose(embodiment), score, hand)
    points = embodiment.fk(q[None])[0]
    if score(points)[0] < 0.01:  # the hand alone cannot: tilt the wrist too
        bounds = embodiment.joint_limits.copy()
        bounds[3:5] = [-WRIST_TILT, WRIST_TILT]
        q = coordinate_search(embodiment, q, score, np.r_[3, 4, hand], bounds=bounds)
        points = embodiment.fk(q[None])[0]
    face = np.flatnonzero(press_face(points)[0])
    return q, face, float(score(points)[0])
