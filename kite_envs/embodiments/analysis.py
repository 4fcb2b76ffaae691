"""Which way a hand closes, from its kinematics alone: per-joint closing directions and
the open pose.

A joint *closes* the hand when moving it brings the distal links it moves (fingertips,
jaw pads) toward the hand's other contact surfaces: the other distal links and the palm
(the root link's template points). Measured by the joint's **approach**: for each
distal link the joint moves, the cosine between the velocity of its centroid and the
direction to each other distal link's centroid and to the palm's, averaged (first order,
at zero wrist rotation). +1: every pad moves straight at the others (a jaw closing);
-1: straight away (a jaw opening); near 0: sideways (a finger flexing beside its
neighbours, a spread, a roll).

- :func:`closing_signs` (n,): +1 where increasing the joint closes the hand, -1 where
  decreasing it does, 0 for the wrist joints, for joints whose approach is within
  ``MIN_APPROACH`` of 0 and for hinges about the finger direction (within
  ``TWIST_DEGREES``: a spread that turns fingers about the approach axis).
- :func:`moving_sides`: how many parts of the hand move apart from each other (a jaw
  and the linkage bars that move with it are one; a stick fixed to the body is one).
- :func:`open_pose` (n,): the hand's open configuration, wrist joints zero. Every joint
  stays at its zero (clipped into its limits: fingers straight) unless it has a closing
  sign and that zero lies at the closed end of its range - within ``CLOSED_END`` of its
  travel from the limit it closes toward - in which case it goes to the other limit. So
  a gripper whose jaws touch at zero (Franka hand, PR2 gripper) opens fully, while
  hands with straight fingers at zero and the built-in Gripper (open at zero) keep
  their zero pose.

Results are cached per embodiment (embodiments are immutable).
"""

from __future__ import annotations

import math
import weakref

import mujoco
import numpy as np

from kite_envs.embodiments.base import Embodiment

#: |approach| below which a joint neither opens nor closes the hand.
MIN_APPROACH = 0.2
#: A zero this close to the closing limit (fraction of the range) counts as closed.
CLOSED_END = 0.1
#: Hinges whose axis is this close to the finger direction are twists (neither open nor close).
TWIST_DEGREES = 30.0
#: Distal links whose motion signatures agree this well (cosine) move as one side.
SAME_SIDE_COSINE = 0.5
#: A joint moves a distal link when its centroid's speed under it is above this share of the largest.
MOVES_SHARE = 0.05
_STEP = 1e-4  # fraction of a joint's range moved to measure its velocity (FK is exact: first order)

_CACHE: "weakref.WeakKeyDictionary[Embodiment, tuple[np.ndarray, np.ndarray]]" = weakref.WeakKeyDictionary()


def rest_pose(embodiment: Embodiment) -> np.ndarray:
    """(n,) every joint at zero clipped into its limits, wrist joints zero (m / rad)."""
    q = embodiment.clip(np.zeros(embodiment.num_joints))
    q[:6] = 0.0
    return q


def _clusters(embodiment: Embodiment) -> tuple[list[np.ndarray], np.ndarray | None]:
    """Template indices of each distal link, and of the palm (the hand's root body)."""
    template = embodiment.template
    distal = [np.flatnonzero((template.body_ids == b) & template.distal)
              for b in np.unique(template.body_ids[template.distal])]
    model = embodiment.model
    from kite_envs.embodiments.wrist import WRIST_BODY

    wrist = model.body(WRIST_BODY).id
    roots = [b for b in range(model.nbody) if int(model.body_parentid[b]) == wrist and b != wrist]
    palm = np.flatnonzero(np.isin(template.body_ids, roots) & ~template.distal)
    return distal, (palm if palm.size else None)


def approach(embodiment: Embodiment, q: np.ndarray, joint: int, step: float | None = None) -> float:
    """How straight ``joint`` (index into ``joint_names``) moves the distal links it moves
    toward the hand's other contact surfaces, at configuration ``q`` (n,): a mean cosine in
    [-1, 1] for increasing the joint (see the module docstring). NaN if it moves no
    distal link. ``step``: the finite-difference step in joint units (default 1e-4 of
    the joint's range, taken toward the inside of the range).
    """
    distal, palm = _clusters(embodiment)
    moved = [i for i, idx in enumerate(distal) if embodiment.joint_mask(idx)[joint]]
    if not moved:
        return float("nan")
    lo, hi = embodiment.joint_limits[joint]
    q = np.asarray(q, dtype=np.float64)
    h = _STEP * (hi - lo) if step is None else step
    q2 = np.repeat(q[None], 2, axis=0)
    if q[joint] + h <= hi:
        q2[1, joint] = q[joint] + h
    else:
        q2[0, joint] = q[joint] - h
    points = embodiment.fk(q2)[0]
    centres = np.stack([points[:, idx].mean(axis=1) for idx in distal], axis=1)  # (2, L, 3)
    palm_centre = points[:, palm].mean(axis=1) if palm is not None else np.zeros((2, 3))
    cosines = []
    for i in moved:
        velocity = centres[1, i] - centres[0, i]
        speed = np.linalg.norm(velocity)
        if speed <= 0:
            continue
        for other in [centres[0, k] for k in range(len(distal)) if k != i] + [palm_centre[0]]:
            towards = other - centres[0, i]
            gap = np.linalg.norm(towards)
            if gap > 1e-9:
                cosines.append(float(velocity @ towards) / (speed * gap))
    return float(np.mean(cosines)) if cosines else 0.0


def _twist_joints(embodiment: Embodiment, q: np.ndarray) -> np.ndarray:
    """(n - 6,) bool: hinges whose axis lies within ``TWIST_DEGREES`` of the finger
    direction (world z at zero wrist rotation): they turn fingers about the approach
    axis (the Barrett spread) rather than open or close them."""
    model = embodiment.model
    data = mujoco.MjData(model)
    data.qpos[:] = embodiment.full_qpos(q)
    mujoco.mj_kinematics(model, data)
    out = np.zeros(embodiment.num_joints - 6, dtype=bool)
    for i, name in enumerate(embodiment.hand_joint_names):
        j = model.joint(name).id
        if int(model.jnt_type[j]) == int(mujoco.mjtJoint.mjJNT_HINGE):
            out[i] = abs(float(data.xaxis[j][2])) > math.cos(math.radians(TWIST_DEGREES))
    return out


def _analyse(embodiment: Embodiment) -> tuple[np.ndarray, np.ndarray]:
    cached = _CACHE.get(embodiment)
    if cached is not None:
        return cached
    n = embodiment.num_joints
    rest = rest_pose(embodiment)
    signs = np.zeros(n, dtype=np.int64)
    opened = rest.copy()
    lo, hi = embodiment.joint_limits.T
    twists = _twist_joints(embodiment, rest)
    for j in range(6, n):
        span = hi[j] - lo[j]
        if span <= 0:
            continue
        if twists[j - 6]:
            continue
        value = approach(embodiment, rest, j)
        if not np.isfinite(value) or abs(value) < MIN_APPROACH:
            continue
        signs[j] = 1 if value > 0 else -1
        closing_limit = hi[j] if signs[j] > 0 else lo[j]
        if abs(closing_limit - rest[j]) <= CLOSED_END * span:
            opened[j] = lo[j] if signs[j] > 0 else hi[j]
    signs.setflags(write=False)
    opened.setflags(write=False)
    _CACHE[embodiment] = (signs, opened)
    return signs, opened


def closing_signs(embodiment: Embodiment) -> np.ndarray:
    """(n,) int: +1 if increasing joint i closes the hand (distal links approach each
    other and the palm), -1 if decreasing it does, 0 for wrist joints and joints with no
    clear effect. Read-only."""
    return _analyse(embodiment)[0]


def open_pose(embodiment: Embodiment) -> np.ndarray:
    """(n,) the hand's open configuration, wrist joints zero (m / rad; a copy).

    Zero (clipped into the limits) for every joint, except joints whose zero is at
    the closed end of their range, which go to the opening limit. For every built-in
    this is ``embodiment.clip(np.zeros(n))`` with the wrist at zero.
    """
    return _analyse(embodiment)[1].copy()


def moving_sides(embodiment: Embodiment) -> int:
    """How many parts of the hand move apart from each other. Two distal links are one
    side when every hand joint moves both or neither (a joint moves a link when its
    centroid's velocity under it is above :data:`MOVES_SHARE` of the largest for that
    link) and moves both the same way (cosine above :data:`SAME_SIDE_COSINE`), at the open
    pose; links that no hand joint moves (a stick fixed to the gripper body) make one side
    of their own. Fingers with joints of their own are sides each; a two-jaw gripper is
    two, however many linkage bars move with each jaw (a 4-bar gripper's inner knuckles
    are leaves of its kinematic tree too). Read-only."""
    clusters = _clusters(embodiment)[0]
    hand = np.arange(6, embodiment.num_joints)
    if not len(hand):  # nothing moves relative to the body: one rigid part (or none)
        return min(len(clusters), 1)
    q0 = open_pose(embodiment)
    lo, hi = embodiment.joint_limits.T
    steps = _STEP * np.maximum(hi[hand] - lo[hand], 1e-6)
    steps = np.where(q0[hand] + steps > hi[hand], -steps, steps)  # into the range (open jaws sit at a limit)
    moved = np.repeat(q0[None], len(hand) + 1, axis=0)
    moved[1 + np.arange(len(hand)), hand] += steps
    points = embodiment.fk(embodiment.clip(moved))[0]
    velocities = []  # per link (J, 3)
    for cluster in clusters:
        centre = points[:, cluster].mean(axis=1)  # (J + 1, 3)
        velocities.append((centre[1:] - centre[0]) / steps[:, None])
    speeds = [np.linalg.norm(v, axis=1) for v in velocities]
    moves = [s > MOVES_SHARE * s.max() if s.max() > 1e-9 else np.zeros(len(s), dtype=bool) for s in speeds]

    def same_side(a: int, b: int) -> bool:
        if not (moves[a] == moves[b]).all():
            return False
        both = moves[a]
        cos = (velocities[a][both] * velocities[b][both]).sum(axis=1) / (speeds[a][both] * speeds[b][both])
        return bool((cos > SAME_SIDE_COSINE).all())

    sides: list[int] = []  # one representative link per side
    for k in range(len(clusters)):
        if not any(same_side(k, rep) for rep in sides):
            sides.append(k)
    return len(sides)
