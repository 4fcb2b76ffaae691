"""Kinematic tools of the scripted expert: wrist rotations, searches and IK on batched FK.

Everything here works on an :class:`~kite_envs.embodiments.base.Embodiment`'s description
alone (joint limits, template points, batched FK), so it serves built-in and imported
robots alike. Units: metres, radians, world frame (the wrist's base frame).
"""

from __future__ import annotations

from typing import Any, Callable

import numpy as np

from kite_envs.embodiments.base import Embodiment

WRIST = slice(0, 6)


def rot_x(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def rot_y(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def rot_z(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def axis_angle(axis: np.ndarray, angle: float) -> np.ndarray:
    """(3, 3) rotation by ``angle`` (rad) about ``axis`` (any length; Rodrigues' formula)."""
    axis = axis / np.linalg.norm(axis)
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + np.sin(angle) * k + (1 - np.cos(angle)) * k @ k


def wrist_rotation(q: np.ndarray) -> np.ndarray:
    """(3, 3) rotation of the wrist joints ``q[3:6]`` (roll, pitch, yaw): Rz(yaw) Ry(pitch)
    Rx(roll), the order the wrist applies them in (see :mod:`kite_envs.embodiments.wrist`)."""
    return rot_z(q[5]) @ rot_y(q[4]) @ rot_x(q[3])


def wrist_angles(rot: np.ndarray) -> np.ndarray:
    """(roll, pitch, yaw) with Rz(yaw) Ry(pitch) Rx(roll) = rot: roll and yaw in [-pi, pi],
    pitch in [-pi/2, pi/2], the wrist's ranges, so every orientation has a solution."""
    pitch = np.arcsin(np.clip(-rot[2, 0], -1.0, 1.0))
    roll = np.arctan2(rot[2, 1], rot[2, 2])
    yaw = np.arctan2(rot[1, 0], rot[0, 0])
    return np.array([roll, pitch, yaw])


def align(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Smallest rotation taking unit vector a to unit vector b."""
    v = np.cross(a, b)
    c = float(np.dot(a, b))
    if np.linalg.norm(v) < 1e-9:
        if c > 0:
            return np.eye(3)
        axis = np.cross(a, [1.0, 0, 0] if abs(a[0]) < 0.9 else [0, 1.0, 0])
        axis /= np.linalg.norm(axis)
        return 2 * np.outer(axis, axis) - np.eye(3)
    k = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])
    return np.eye(3) + k + k @ k / (1 + c)


def with_wrist(q_hand: np.ndarray, angles: np.ndarray) -> np.ndarray:
    """``q_hand`` with the wrist at the origin and turned to ``angles`` (roll, pitch, yaw)."""
    q = q_hand.copy()
    q[:3] = 0.0
    q[3:6] = angles
    return q


def place(embodiment: Embodiment, q: np.ndarray, point: int | np.ndarray, target: np.ndarray) -> np.ndarray:
    """``q`` with the wrist translated so that template point(s) ``point`` (their mean)
    land on ``target``: exact, since template points move rigidly with the wrist's slides."""
    q = q.copy()
    q[:3] = 0.0
    points = embodiment.fk(q[None])[0][0]
    current = points[point] if np.ndim(point) == 0 else points[point].mean(axis=0)
    q[:3] = np.asarray(target) - current
    return q


def turn(q: np.ndarray, yaw: float, centre_xy: np.ndarray) -> np.ndarray:
    """A configuration planned about the world origin, turned by ``yaw`` about world z and
    moved by ``centre_xy``: the hand does the same thing to an object turned and moved so."""
    rot = rot_z(yaw)
    out = q.copy()
    out[:2] = rot[:2, :2] @ q[:2] + centre_xy
    out[3:6] = wrist_angles(rot @ wrist_rotation(q))
    return out


def coordinate_search(embodiment: Embodiment, q0: np.ndarray, score: Callable[[np.ndarray], np.ndarray],
                      joints: np.ndarray, sweeps: int = 3, samples: int = 9,
                      bounds: np.ndarray | None = None) -> np.ndarray:
    """Maximise ``score(points (B, T, 3)) -> (B,)`` over ``joints`` one joint at a time,
    each joint tried at ``samples`` values over its range (or ``bounds`` (n, 2)), then finer
    around the best. A joint moves only to a strictly better value."""
    q = q0.astype(np.float64).copy()
    lo, hi = (embodiment.joint_limits if bounds is None else np.asarray(bounds)).T
    for sweep in range(sweeps):
        for j in joints:
            if sweep == 0:
                values = np.linspace(lo[j], hi[j], samples)
            else:
                half = 0.5 * 0.25 ** sweep * (hi[j] - lo[j])
                values = np.clip(np.linspace(q[j] - half, q[j] + half, samples), lo[j], hi[j])
            values = np.insert(values, 0, q[j])  # the current value first: ties keep it
            candidates = np.repeat(q[None], len(values), axis=0)
            candidates[:, j] = values
            points = embodiment.fk(candidates)[0]
            q[j] = values[int(np.argmax(score(points)))]
    return q


def dls_ik(embodiment: Embodiment, q0: np.ndarray, residual: Callable[[np.ndarray, np.ndarray, Any], np.ndarray],
           select: Callable[[np.ndarray, np.ndarray], Any], iters: int = 80, damping: float = 0.01,
           max_step: float = 0.2, eps: float = 1e-5, prior: np.ndarray | None = None,
           prior_weight: np.ndarray | float = 0.0) -> tuple[np.ndarray, float]:
    """Damped-least-squares IK over all joints (Levenberg-Marquardt: a step is kept only if
    it lowers the cost, else the damping grows), Jacobian by finite differences of batched FK.

    ``select(points (T, 3), normals (T, 3))`` picks what the residual depends on
    discretely (e.g. which template points of a finger face the object) at the current
    configuration; ``residual(points (B, T, 3), normals (B, T, 3), selection) -> (B, m)``
    is then differentiated with that choice fixed. ``prior`` adds ``prior_weight * (q -
    prior)`` to the residual (stay near a configuration). ``damping``: the initial
    Marquardt factor. Returns the configuration (within limits) and its task residual norm.
    """
    n = embodiment.num_joints
    q = embodiment.clip(q0.astype(np.float64))
    eye = eps * np.eye(n)
    w2 = np.broadcast_to(np.asarray(prior_weight, dtype=np.float64) ** 2, (n,)) if prior is not None else np.zeros(n)
    anchor = prior if prior is not None else q

    def cost(config: np.ndarray) -> float:
        points, normals = embodiment.fk(config[None])
        r = residual(points, normals, select(points[0], normals[0]))[0]
        return float(r @ r + (w2 * (config - anchor) ** 2).sum())

    lam = damping
    for _ in range(iters):
        points, normals = embodiment.fk(np.vstack([q[None], q[None] + eye]))
        chosen = select(points[0], normals[0])
        r = residual(points, normals, chosen)
        jac = ((r[1:] - r[0]) / eps).T  # (m, n)
        gradient = jac.T @ r[0] + w2 * (q - anchor)
        hessian = jac.T @ jac + np.diag(w2)
        current = float(r[0] @ r[0] + (w2 * (q - anchor) ** 2).sum())
        for _attempt in range(6):
            dq = np.linalg.solve(hessian + lam * np.diag(np.diag(hessian) + 1e-6), -gradient)
            norm = np.linalg.norm(dq)
            if norm > max_step:
                dq *= max_step / norm
            trial = embodiment.clip(q + dq)
            if cost(trial) < current:
                q, lam = trial, max(lam / 3.0, 1e-7)
                break
            lam *= 4.0
        else:
            break  # no step lowers the cost: a (local) minimum
        if norm < 1e-7:
            break
    points, normals = embodiment.fk(q[None])
    return q, float(np.linalg.norm(residual(points, normals, select(points[0], normals[0]))[0]))


def outside_box(points: np.ndarray, centre: np.ndarray, half: np.ndarray, margin: float) -> np.ndarray:
    """(B, T) how deep (m, >= 0) each point is inside an axis-aligned box grown by ``margin``."""
    local = points - centre
    return np.maximum(np.min(half + margin - np.abs(local), axis=2), 0.0)


def inside_cylinder(points: np.ndarray, axis_xy: np.ndarray, radius: float, z_range: tuple[float, float],
                    margin: float) -> np.ndarray:
    """(B, T) how deep (m, >= 0) each point is inside an upright cylinder grown by ``margin``."""
    radial = radius + margin - np.linalg.norm(points[..., :2] - axis_xy, axis=-1)
    below_top = z_range[1] + margin - points[..., 2]
    above_bottom = points[..., 2] - (z_range[0] - margin)
    return np.maximum(np.minimum(np.minimum(radial, below_top), above_bottom), 0.0)
