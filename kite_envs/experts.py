"""Privileged scripted experts: one mechanism for every (task, embodiment).

The expert knows nothing robot-specific beyond the ``Embodiment`` description
(joint limits, template points, batched FK), so it also drives robots imported from
URDF/MJCF. Tasks describe *what* to touch with contact goals (:class:`GraspGoal`,
:class:`PressGoal`); the expert turns a goal into joint-target waypoints:

- **Press** (:func:`press_plan`): a hand posture from coordinate search over the hand
  joints with batched FK, in which one pressing face sticks out below every template
  point that is not right next to it; the wrist translation that puts that face on the
  goal is exact (template points move rigidly with the wrist's slides); the face then
  pushes 2 mm per step to beyond the part's travel.
- **Grasp** (:func:`pinch_candidates`, :func:`grasp_plan`): for every pair of distal
  links, damped-least-squares IK over all joints (Jacobian by finite differences of
  batched FK) puts the two links' pads - their template points facing the box - on
  opposite faces of a box at a canonical pose, with no other template point inside the
  box or under the table; pre-grasp (2 cm open) and squeeze (2 cm inside) poses keep the
  wrist. The best candidates are tried once in a private sandbox copy of the task
  (:func:`verified_grasp`) and the first that succeeds is kept. Per episode the grasp is
  turned and moved to the box's pose (a quarter-turn-symmetric box: the turn needing the
  least wrist rotation), then: above, pre-grasp, touch, squeeze, lift.
- Waypoints are held for as many steps as the env's rate limit needs to reach them, plus
  a settle time (:func:`_timed`).

Units: metres, radians, world frame.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from typing import Any, Callable

import gymnasium as gym
import numpy as np

from kite_envs.embodiments.base import Embodiment
from kite_envs.embodiments.wrist import HAND_MOUNT_QUAT
from kite_envs.kinematics import quat_to_mat
from kite_envs.tasks.base import GraspGoal, PressGoal

_WRIST = slice(0, 6)
SQUEEZE = 0.02  # m: grasp targets this far inside the object's faces, so the servos grip


# ----------------------------------------------------------------------------- rotations
def _rot_x(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def _rot_y(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def _rot_z(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def wrist_angles(rot: np.ndarray) -> np.ndarray:
    """(roll, pitch, yaw) with Rx(roll) Ry(pitch) Rz(yaw) = rot (the wrist's joint order):
    roll and yaw in [-pi, pi], pitch in [-pi/2, pi/2], the wrist's ranges, so every
    orientation has a solution."""
    pitch = np.arcsin(np.clip(rot[0, 2], -1.0, 1.0))
    roll = np.arctan2(-rot[1, 2], rot[2, 2])
    yaw = np.arctan2(-rot[0, 1], rot[0, 0])
    return np.array([roll, pitch, yaw])


def _align(a: np.ndarray, b: np.ndarray) -> np.ndarray:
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


# ----------------------------------------------------------------------------- hand analysis
def coordinate_search(embodiment: Embodiment, q0: np.ndarray, score: Callable[[np.ndarray], np.ndarray],
                      joints: np.ndarray, sweeps: int = 3, samples: int = 9) -> np.ndarray:
    """Maximise ``score(points (B, T, 3)) -> (B,)`` over ``joints`` one joint at a time,
    each joint tried at ``samples`` values over its range, then finer around the best."""
    q = q0.astype(np.float64).copy()
    lo, hi = embodiment.joint_limits.T
    for sweep in range(sweeps):
        for j in joints:
            if sweep == 0:
                values = np.linspace(lo[j], hi[j], samples)
            else:
                half = 0.5 * 0.25 ** sweep * (hi[j] - lo[j])
                values = np.clip(np.linspace(q[j] - half, q[j] + half, samples), lo[j], hi[j])
            values = np.append(values, q[j])
            candidates = np.repeat(q[None], len(values), axis=0)
            candidates[:, j] = values
            points = embodiment.fk(candidates)[0]
            q[j] = values[int(np.argmax(score(points)))]
    return q


@dataclass(frozen=True)
class HandPostures:
    """Postures of one embodiment, computed from its template alone (wrist at zero)."""

    closed: np.ndarray  # (n,) grasp synergy end
    open: np.ndarray  # (n,) pre-grasp: the rest pose, fingers straight
    press: np.ndarray  # (n,) one point sticking out downwards
    press_points: np.ndarray  # template indices of the pressing face
    grasp_centre: np.ndarray  # (3,) wrist-frame centre of the closed distal points
    approach: np.ndarray  # (3,) wrist-frame unit axis from palm points to the grasp centre
    clusters: tuple[np.ndarray, ...]  # template indices of each distal link


def _clusters(embodiment: Embodiment) -> tuple[np.ndarray, ...]:
    t = embodiment.template
    bodies = np.unique(t.body_ids[t.distal])
    return tuple(np.flatnonzero(t.body_ids == b) for b in bodies)


def _palm_points(embodiment: Embodiment) -> np.ndarray:
    """Template indices on the hand's root body (the palm, or a gripper's housing)."""
    model = embodiment.model
    wrist = model.body("kite_wrist").id
    roots = {b for b in range(model.nbody) if model.body_parentid[b] == wrist}
    idx = np.flatnonzero(np.isin(embodiment.template.body_ids, list(roots)))
    return idx if idx.size else np.flatnonzero(~embodiment.template.distal)


def _cluster_means(points: np.ndarray, clusters: tuple[np.ndarray, ...]) -> np.ndarray:
    return np.stack([points[:, c].mean(axis=1) for c in clusters], axis=1)  # (B, C, 3)


PRESS_FACE = 0.001  # m: template points this close to the lowest one form the pressing face


def _press_face(points: np.ndarray) -> np.ndarray:
    """(B, T) bool: the lowest points of each configuration (its pressing face)."""
    return points[:, :, 2] <= points[:, :, 2].min(axis=1, keepdims=True) + PRESS_FACE


def _press_score(radius: float) -> Callable[[np.ndarray], np.ndarray]:
    """Clearance of everything farther than ``radius`` (horizontally) from the pressing face's centre."""
    def score(points: np.ndarray) -> np.ndarray:
        face = _press_face(points)
        centre = (points * face[..., None]).sum(axis=1) / face.sum(axis=1, keepdims=True)
        horizontal = np.linalg.norm(points[:, :, :2] - centre[:, None, :2], axis=2)
        far_z = np.where(horizontal > radius, points[:, :, 2], np.inf).min(axis=1)
        return np.minimum(far_z - points[:, :, 2].min(axis=1), 0.05)  # beyond 5 cm clearance is plenty
    return score


@lru_cache(maxsize=None)
def hand_postures(embodiment: Embodiment, press_radius: float = 0.016) -> HandPostures:
    """Closed, open and press postures of ``embodiment`` (cached per embodiment)."""
    n = embodiment.num_joints
    hand = np.arange(6, n)
    rest = embodiment.clip(np.zeros(n))
    rest[_WRIST] = 0.0
    clusters = _clusters(embodiment)

    palm_idx = _palm_points(embodiment)

    def curl(points: np.ndarray) -> np.ndarray:  # fingertips drawn to the palm: a power grasp
        means = _cluster_means(points, clusters)
        palm = points[:, palm_idx].mean(axis=1, keepdims=True)
        return -((means - palm) ** 2).sum(axis=(1, 2))

    closed = coordinate_search(embodiment, rest, curl, hand)
    opened = rest.copy()  # pre-grasp: straight fingers (a gripper's jaws open)
    press = coordinate_search(embodiment, rest, _press_score(press_radius), hand)
    points_closed = embodiment.fk(closed[None])[0][0]
    grasp_centre = _cluster_means(points_closed[None], clusters)[0].mean(axis=0)
    palm = points_closed[palm_idx].mean(axis=0)
    approach = grasp_centre - palm
    approach /= np.linalg.norm(approach)
    press_points = embodiment.fk(press[None])[0][0]
    face = np.flatnonzero(_press_face(press_points[None])[0])
    return HandPostures(closed, opened, press, face, grasp_centre, approach, clusters)


# ----------------------------------------------------------------------------- plans
@dataclass
class Waypoint:
    """Joint targets ``q`` (n,), held ``settle`` control steps after the rate-limited
    targets reach them."""

    q: np.ndarray
    settle: int


def _with_wrist(q_hand: np.ndarray, angles: np.ndarray) -> np.ndarray:
    q = q_hand.copy()
    q[:3] = 0.0
    q[3:6] = angles
    return q


def _place(embodiment: Embodiment, q: np.ndarray, point: int | np.ndarray, target: np.ndarray) -> np.ndarray:
    """q with the wrist translated so that template point(s) ``point`` (mean) land on ``target``."""
    q = q.copy()
    q[:3] = 0.0
    points = embodiment.fk(q[None])[0][0]
    current = points[point] if np.ndim(point) == 0 else points[point].mean(axis=0)
    q[:3] = np.asarray(target) - current
    return q


def dls_ik(embodiment: Embodiment, q0: np.ndarray, residual: Callable[[np.ndarray, np.ndarray, Any], np.ndarray],
           select: Callable[[np.ndarray, np.ndarray], Any], iters: int = 80, damping: float = 0.01,
           max_step: float = 0.1, eps: float = 1e-5, prior: np.ndarray | None = None,
           prior_weight: np.ndarray | float = 0.0) -> tuple[np.ndarray, float]:
    """Damped-least-squares IK over all joints, Jacobian by finite differences of batched FK.

    ``select(points (T, 3), normals (T, 3))`` picks what the residual depends on
    discretely (e.g. which template points of a finger face the object) at the current
    configuration; ``residual(points (B, T, 3), normals (B, T, 3), selection) -> (B, m)``
    is then differentiated with that choice fixed. ``prior`` adds ``prior_weight * (q -
    prior)`` to the residual (stay near a configuration). Returns the configuration (within
    limits) and its task residual norm.
    """
    n = embodiment.num_joints
    q = embodiment.clip(q0.astype(np.float64))
    eye = eps * np.eye(n)
    w2 = np.broadcast_to(np.asarray(prior_weight, dtype=np.float64) ** 2, (n,)) if prior is not None else np.zeros(n)
    for _ in range(iters):
        batch = np.vstack([q[None], q[None] + eye])
        points, normals = embodiment.fk(batch)
        chosen = select(points[0], normals[0])
        r = residual(points, normals, chosen)
        jac = ((r[1:] - r[0]) / eps).T  # (m, n)
        gradient = jac.T @ r[0] + (w2 * (q - prior) if prior is not None else 0.0)
        dq = np.linalg.solve(jac.T @ jac + np.diag(w2) + damping**2 * np.eye(n), -gradient)
        norm = np.linalg.norm(dq)
        if norm > max_step:
            dq *= max_step / norm
        q = embodiment.clip(q + dq)
        if norm < 1e-6:
            break
    points, normals = embodiment.fk(q[None])
    return q, float(np.linalg.norm(residual(points, normals, select(points[0], normals[0]))[0]))


@dataclass(frozen=True)
class PinchGrasp:
    """A two-sided grasp of a box at the canonical pose (centre (0, 0, half_z), yaw 0):
    configurations before contact (``pre``), at contact (``touch``) and squeezing."""

    pre: np.ndarray
    touch: np.ndarray
    squeeze: np.ndarray
    clusters: tuple[int, int]
    error: float


def _pinch_residual(embodiment: Embodiment, pair: tuple[np.ndarray, np.ndarray], centre: np.ndarray,
                    half: np.ndarray, gap: float) -> tuple[Callable, Callable]:
    """Residual for touching the box's -x and +x faces with the two clusters of ``pair``
    (``gap`` outside the faces; negative: inside, to squeeze), their pads facing the box,
    no other template point in the box or under the table."""
    faces = [centre - [half[0] + gap, 0, 0], centre + [half[0] + gap, 0, 0]]
    inward = [np.array([1.0, 0, 0]), np.array([-1.0, 0, 0])]
    others = np.setdiff1d(np.arange(len(embodiment.template)), np.concatenate(pair))
    margin = 0.004

    def select(points: np.ndarray, normals: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        # each cluster's pad: its points whose normals face the box (else its most advanced point)
        pads = []
        for c, u in zip(pair, inward):
            facing = c[normals[c] @ u > 0.7]
            pads.append(facing if facing.size else c[[int(np.argmax(points[c] @ u))]])
        return tuple(pads)

    def residual(points: np.ndarray, normals: np.ndarray, pads: tuple[np.ndarray, np.ndarray]) -> np.ndarray:
        parts = []
        for pad, face, u in zip(pads, faces, inward):
            parts.append((points[:, pad].mean(axis=1) - face) * 10.0)
            parts.append((normals[:, pad].mean(axis=1) - u) * 0.05)
        local = points[:, others] - centre
        depth = np.min(half + margin - np.abs(local), axis=2)
        parts.append(np.maximum(depth, 0.0) * 10.0)
        parts.append(np.maximum(margin - points[:, :, 2], 0.0) * 10.0)
        return np.concatenate(parts, axis=1)

    return residual, select


@lru_cache(maxsize=None)
def pinch_candidates(embodiment: Embodiment, half: tuple[float, float, float], keep: int = 6) -> tuple[PinchGrasp, ...]:
    """Two-sided grasps of a box of ``half`` extents (m) at the canonical pose, best first.

    Every pair of distal links is tried from eight starting wrist orientations (fingers
    down or palm down, four yaws); the ``keep`` pairs with the smallest IK residual are
    refined and returned with their pre-grasp and squeeze configurations.
    """
    half_arr = np.asarray(half)
    centre = np.array([0.0, 0.0, half_arr[2]])
    postures = hand_postures(embodiment)
    clusters = postures.clusters
    mount = quat_to_mat(np.array(HAND_MOUNT_QUAT))
    palm_down = wrist_angles(_align(mount @ postures.approach, np.array([0.0, 0, -1])))
    found = []
    for i in range(len(clusters)):
        for j in range(i + 1, len(clusters)):
            pair = (clusters[i], clusters[j])
            residual, select = _pinch_residual(embodiment, pair, centre, half_arr, 0.0)
            best = None
            for angles in (np.zeros(3), palm_down):
                for yaw in (0.0, np.pi / 2, np.pi, -np.pi / 2):
                    q0 = _with_wrist(postures.open, angles + np.array([0, 0, yaw]))
                    q0 = _place(embodiment, q0, np.concatenate(pair), centre + [0, 0, 0.03])
                    q, err = dls_ik(embodiment, q0, residual, select, iters=50)
                    if best is None or err < best[0]:
                        best = (err, q)
            found.append((best[0], (i, j), best[1]))
    found.sort(key=lambda f: f[0])
    grasps = []
    for _, (i, j), q in found[:keep]:
        pair = (clusters[i], clusters[j])
        solved = {}
        # pre-grasp and squeeze keep the contact pose's wrist: only the fingers open or close
        weight = np.r_[np.full(6, 3.0), np.full(embodiment.num_joints - 6, 0.05)]
        for name, gap in (("touch", 0.0), ("pre", 0.02), ("squeeze", -SQUEEZE)):
            residual, select = _pinch_residual(embodiment, pair, centre, half_arr, gap)
            if name == "touch":
                solved[name] = dls_ik(embodiment, q, residual, select, iters=120)
            else:
                touch = solved["touch"][0]
                solved[name] = dls_ik(embodiment, touch, residual, select, iters=120, prior=touch,
                                      prior_weight=weight)
        grasps.append(PinchGrasp(solved["pre"][0], solved["touch"][0], solved["squeeze"][0], (i, j),
                                 solved["touch"][1]))
    return tuple(sorted(grasps, key=lambda g: g.error))


def _turn(q: np.ndarray, yaw: float, centre_xy: np.ndarray) -> np.ndarray:
    """A canonical-pose configuration turned by ``yaw`` about world z and moved to ``centre_xy``."""
    rot = _rot_z(yaw)
    wrist_rot = _rot_x(q[3]) @ _rot_y(q[4]) @ _rot_z(q[5])
    angles = wrist_angles(rot @ wrist_rot)
    out = q.copy()
    out[:2] = rot[:2, :2] @ q[:2] + centre_xy
    out[3:6] = angles
    return out


def grasp_plan(embodiment: Embodiment, goal: GraspGoal, grasp: PinchGrasp) -> list[Waypoint]:
    """Two-sided grasp: open pinch above the box, descend, squeeze, lift."""
    options = []
    for k in range(4):  # the box looks the same every quarter turn: pick the least wrist rotation
        turned = [_turn(q, goal.yaw + k * np.pi / 2, goal.centre[:2]) for q in (grasp.pre, grasp.touch,
                                                                               grasp.squeeze)]
        options.append((float(np.abs(turned[1][3:6]).sum()), turned))
    pre, touch, squeeze = min(options, key=lambda o: o[0])[1]
    lo, hi = embodiment.joint_limits.T
    limit = lo[2], hi[2]
    above = pre.copy()
    above[2] = min(pre[2] + 0.08, limit[1])
    lifted = squeeze.copy()
    lifted[2] = min(squeeze[2] + goal.lift, limit[1])
    return [Waypoint(above, 2), Waypoint(pre, 2), Waypoint(touch, 1), Waypoint(squeeze, 6),
            Waypoint(lifted, 1000)]


def press_plan(embodiment: Embodiment, goal: PressGoal) -> list[Waypoint]:
    """Fingers down in the press posture, the pressing face over the goal, push, hold."""
    postures = hand_postures(embodiment)
    angles = np.array([0.0, 0.0, (goal.yaw + np.pi) % (2 * np.pi) - np.pi])
    q = _with_wrist(postures.press, angles)
    face = postures.press_points
    above = _place(embodiment, q, face, goal.point + [0, 0, 0.05])
    touch = _place(embodiment, q, face, goal.point + [0, 0, 0.005])
    plan = [Waypoint(above, 2), Waypoint(touch, 2)]
    # push 2 mm per step
    for depth in np.arange(0.002, goal.travel + 0.005 + 1e-9, 0.002):
        wp = _place(embodiment, q, face, goal.point - [0, 0, min(depth, goal.travel + 0.005)])
        plan.append(Waypoint(wp, 0))
    plan[-1].settle = 1000
    return plan


_VERIFIED: dict[tuple[Embodiment, str, tuple[float, ...]], PinchGrasp] = {}


def clear_plan_caches() -> None:
    """Forget every cached posture, grasp search and verified grasp, so the next expert
    plans as in a fresh process (benchmarks of the first plan need this)."""
    hand_postures.cache_clear()
    pinch_candidates.cache_clear()
    _VERIFIED.clear()


PLANNING_SEED = 2**31 - 1  # sandbox episodes only; evaluation seeds never reach it


def verified_grasp(env: Any, goal: GraspGoal) -> PinchGrasp:
    """The first candidate grasp that succeeds in a sandbox copy of the task (a private
    env of the same task and embodiment, seeded with ``PLANNING_SEED``), else the best by
    IK residual. Cached per (embodiment, task, box size) for the process."""
    half = tuple(float(h) for h in goal.half_extents)
    key = (env.embodiment, env.task.name, half)  # the object itself: an id could be reused
    if key in _VERIFIED:
        return _VERIFIED[key]
    from kite_envs.env import KiteEnv

    candidates = pinch_candidates(env.embodiment, half)
    chosen = candidates[0]
    sandbox = KiteEnv(type(env.task)(), env.embodiment, num_points=16, camera_resolution=8)
    for grasp in candidates:
        sandbox.reset(seed=PLANNING_SEED)
        sandbox_goal = sandbox.task.expert_goals(sandbox.model, sandbox.data)[0]
        plan = _timed(grasp_plan(env.embodiment, sandbox_goal, grasp), sandbox.target, sandbox.max_delta)
        if _rollout(sandbox, plan, sandbox.task.horizon):
            chosen = grasp
            break
    sandbox.close()
    _VERIFIED[key] = chosen
    return chosen


def _timed(waypoints: list[Waypoint], start: np.ndarray, max_delta: np.ndarray) -> list[tuple[np.ndarray, int]]:
    """Each waypoint lasts as long as the rate limit needs to reach it, plus its settle time."""
    plan, previous = [], start
    for wp in waypoints:
        plan.append((wp.q, int(np.ceil(np.max(np.abs(wp.q - previous) / max_delta))) + wp.settle))
        previous = wp.q
    return plan


def _target_at(plan: list[tuple[np.ndarray, int]], step: int) -> np.ndarray:
    elapsed = 0
    for q, steps in plan:
        elapsed += steps
        if step < elapsed:
            return q
    return plan[-1][0]


def _rollout(env: Any, plan: list[tuple[np.ndarray, int]], horizon: int) -> bool:
    for t in range(horizon):
        _, _, terminated, truncated, info = env.step(env.embodiment.clip(_target_at(plan, t)))
        if info["is_success"]:
            return True
        if terminated or truncated:
            return False
    return False


class ScriptedExpert:
    """Privileged scripted policy for a ``KiteEnv`` (any task, any embodiment).

    Call :meth:`reset` right after ``env.reset``; then :meth:`act` once per step.
    It reads the task's contact goals from the simulator (privileged), never the
    observation, and returns absolute joint targets in the action order.
    """

    def __init__(self, env: gym.Env) -> None:
        self.env = env.unwrapped
        self.embodiment: Embodiment = self.env.embodiment
        self._plan: list[tuple[np.ndarray, int]] = []
        self._step = 0

    def reset(self, seed: int | None = None) -> None:
        """Plan the episode from the current (just reset) simulator state. ``seed`` is
        accepted for API symmetry; the expert is deterministic."""
        del seed
        goals = self.env.task.expert_goals(self.env.model, self.env.data)
        waypoints: list[Waypoint] = []
        for goal in goals:
            if isinstance(goal, GraspGoal):
                waypoints += grasp_plan(self.embodiment, goal, verified_grasp(self.env, goal))
            elif isinstance(goal, PressGoal):
                waypoints += press_plan(self.embodiment, goal)
            else:
                raise TypeError(f"no expert skill for goal {type(goal).__name__}")
        self._plan = _timed(waypoints, self.env.target, self.env.max_delta)
        self._step = 0

    def act(self, observation: Any = None) -> np.ndarray:
        """Joint targets for the current step (the observation is not needed)."""
        if not self._plan:
            raise RuntimeError("call expert.reset() after env.reset() before act()")
        q = _target_at(self._plan, self._step)
        self._step += 1
        return self.embodiment.clip(q).astype(np.float32)


def make_expert(env: gym.Env) -> ScriptedExpert:
    """The scripted expert for ``env`` (a ``KiteEnv``, wrapped or not)."""
    return ScriptedExpert(env)
