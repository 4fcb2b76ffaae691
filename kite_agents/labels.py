"""Demonstration frames -> intent labels (the patches whose E(.) the policy imitates).

Contact sets say where the object *is* touched at a frame; the policy must say where it
is *to be* touched, in a form the decoder can move toward. The rule, per frame ``t`` of a
source episode (``c_t``: the canonical patches of the frame's contact set):

* **in contact soon** (frame ``t + LOOKAHEAD`` has contacts): ``c_{t+LOOKAHEAD}`` moved
  :data:`SQUEEZE` m *into* the object along its normals. Looking ahead keeps the motion
  going (a lift, a stroke); the inward shift makes a grasp squeeze and a press push, since
  the servos then drive the links toward points inside the surface.
* **approaching** (no contact yet, first contact at ``j > t + LOOKAHEAD``): the squeezed
  ``c_j`` moved *out* of the object by ``min(max, STANDOFF_RATE * (j - LOOKAHEAD - t))``: a
  pre-contact pose that closes in as contact nears, so links come from outside instead of
  sweeping through the object. The standoff shrinks by :data:`STANDOFF_RATE` every frame
  up to the maximum (8 cm) and runs on into the squeeze without a jump, so every step of
  the ramp is the same: with a flat plateau (a 2 cm one made the trained policy hover for
  the whole CubePick episode), or a ramp that stopped 15 mm out and then jumped 21 mm into
  the contact, pi's closed loop found a fixed point above the object (KeyboardPress: 3 mm
  above the key for the whole episode).
* **let up, not pushed**: a contact moving out along its normal (more than
  :data:`RELEASE_SPEED` per frame: the pump head coming back up under the finger) is moved
  ``SQUEEZE`` *out* instead of in: pushing 6 mm into a head that is being let up held it
  40 % down, and following it exactly still held the Composite's stick on it (60 %), so
  the stroke never completed. Only presses are followed out (the patches of no opposing
  pair, ``let_up="presses"``, the default): a grasp's contacts are squeezed however they
  move. In CubePick the Gripper's pad contacts drift outward in 15.8 % of the frames, and
  following every contact out (``let_up="all"``, the rule before 2026-12-25, with which
  the shipped BottlePump pis were trained) lets the grasp out there.
* **a grasp is approached as a grasp**: when an opposing pair (a squeeze) is made within
  :data:`GRASP_WINDOW` frames of the first contact, the touches before the grasp is
  complete (the squeezing frame of that window with the most patches: the neck pinch
  and the presser on the pump head) are no intent of their own - a fingertip grazing the
  pump head on its way to the neck, one finger on the neck a frame before the other -
  and every frame up to it is an approach toward the whole grasp. Approached through a
  single-finger touch, the target robot met the pinch with that finger on the neck and
  its thumb 10 cm away, swung the hand round to oppose them and tipped the bottle; given
  the pinch alone, it chose a pinch from which no third finger reached the pump head.
  Of that window's frames with the most patches, the first whose pinch opposes within
  25 degrees (:data:`SETTLED_COS`) is the grasp aimed at, if there is one: the Wuji
  hand's fingertips close on the cube's top edges first (their normals 53 degrees apart
  from opposing, 25 mm above the centre) and settle on its faces at mid-height six frames
  later, and approached toward the edges the target robots pinched the top (``oracle``
  from the Wuji hand: 4 of 60 cubes lifted on the matrix's cells, 11 of 60 aimed at the
  settled grasp).
* **after the last contact**: the last contact set moved out by ``max`` (let go, back
  off). An episode without contacts gets empty patches.
"""

from __future__ import annotations

import numpy as np

from kite_agents.canonical import canonicalize, empty_patches, shifted
from kite_agents.refine import holds_and_presses, squeezed

LOOKAHEAD = 2  # frames (0.1 s at 20 Hz)
SQUEEZE = 0.006  # m into the surface
STANDOFF_MAX = 0.08  # m, for the patches of a squeeze (an opposing pair)
HOLD_PRESS_STANDOFF_MAX = 0.03  # m, for every patch of a set that both squeezes and presses (a hold-and-press)
POKE_STANDOFF_MAX = 0.08  # m, for the other patches (presses); kept apart so the two can be tuned apart
STANDOFF_RATE = 0.005  # m per frame of time to contact
RELEASE_SPEED = 0.0005  # m per frame out along the normal: a contact being let up
MATCH_RADIUS = 0.02  # m: a patch this close to one of the frame before is the same contact
GRASP_WINDOW = 12  # frames (0.6 s): a squeeze this soon after the first contact is what the approach aims at
SETTLED_COS = -0.9  # a grasp whose normals oppose this well (within 25 deg) has settled on the object's faces


def backed_off(patches: np.ndarray, frames_to_contact: float | None) -> np.ndarray:
    """Patches (K, 8) moved out along their normals: ``min(max, STANDOFF_RATE * frames)``
    (``None``: the maximum), the maximum being :data:`STANDOFF_MAX` for squeezed patches,
    :data:`POKE_STANDOFF_MAX` for the others, and :data:`HOLD_PRESS_STANDOFF_MAX` for all
    patches of a set that has both."""
    # A hold-and-press is approached as one grasp, every patch at one standoff: a press 8 cm
    # up over a hold 8 cm out is a pose no rigid hand-and-stick can take, and the target
    # robot chose its fingers for that pose.
    squeeze = squeezed(patches)
    limit = np.where(squeeze, STANDOFF_MAX, POKE_STANDOFF_MAX)
    if holds_and_presses(patches):
        limit[:] = HOLD_PRESS_STANDOFF_MAX
    distance = limit if frames_to_contact is None else np.minimum(limit, STANDOFF_RATE * frames_to_contact)
    out = patches.copy()
    out[:, :3] += out[:, 3:6] * distance[:, None] * out[:, 7:8]
    return out


LET_UP = ("all", "presses")  # which contacts moving out along their normals are followed out (pushed)


def opposition(patches: np.ndarray) -> float:
    """The least cosine between two present patches' normals of ``patches`` (K, 8): -1 for
    a pinch on parallel faces, 1 for a set of one patch."""
    normals = patches[patches[:, 7] > 0.5, 3:6]
    return float((normals @ normals.T).min()) if len(normals) else 1.0


def check_let_up(let_up: str) -> str:
    """``let_up`` if it is one of :data:`LET_UP`, else a ValueError naming them."""
    if let_up not in LET_UP:
        raise ValueError(f"let_up must be one of {', '.join(LET_UP)}, got {let_up!r}")
    return let_up


def pushed(patches: np.ndarray, before: np.ndarray | None, let_up: str = "presses") -> np.ndarray:
    """Patches (K, 8) moved :data:`SQUEEZE` into the object, except those moving out of it
    (faster than :data:`RELEASE_SPEED` along their normal since the frame ``before``),
    which are moved :data:`SQUEEZE` *out*: a press being let up is let up, or the
    spring-loaded pump head never comes all the way back up under the target robot.
    ``let_up``: only "presses" (those of no opposing pair; the default), or "all" such patches."""
    depth = np.full(len(patches), SQUEEZE, dtype=np.float32)
    if before is not None and (before[:, 7] > 0.5).any():
        earlier = before[before[:, 7] > 0.5]
        followed = patches[:, 7] > 0.5
        if let_up == "presses":
            followed &= ~squeezed(patches)
        for k in np.flatnonzero(followed):
            gap = np.linalg.norm(earlier[:, :3] - patches[k, :3], axis=1)
            if gap.min() < MATCH_RADIUS:
                outward = float((patches[k, :3] - earlier[gap.argmin(), :3]) @ patches[k, 3:6])
                if outward > RELEASE_SPEED:
                    depth[k] = -SQUEEZE
    out = patches.copy()
    out[:, :3] -= out[:, 3:6] * depth[:, None] * out[:, 7:8]
    return out


def frame_patches(points: np.ndarray, normals: np.ndarray, counts: np.ndarray) -> np.ndarray:
    """(F, K, 8) canonical patches of each frame's contact set (padded arrays, ``counts`` rows used)."""
    return np.stack([canonicalize(points[t, :counts[t]], normals[t, :counts[t]]) for t in range(len(counts))])


def grasp_aim(patches: np.ndarray) -> int | None:
    """The frame of ``patches`` (F, K, 8) whose grasp the approach aims at (module docstring:
    "a grasp is approached as a grasp"), or None if no squeeze is made within
    :data:`GRASP_WINDOW` frames of the first contact."""
    contact_frames = np.flatnonzero(patches[:, :, 7].max(axis=1) > 0)
    if len(contact_frames) == 0:
        return None
    squeezes = np.flatnonzero([squeezed(frame).any() for frame in patches])
    grasp = squeezes[(squeezes >= contact_frames[0]) & (squeezes <= contact_frames[0] + GRASP_WINDOW)]
    if len(grasp) == 0:
        return None
    count = patches[grasp, :, 7].sum(axis=1)
    fullest = grasp[count == count.max()]
    settled = [int(f) for f in fullest if opposition(patches[f]) < SETTLED_COS]
    return settled[0] if settled else int(fullest[0])


def episode_labels(patches: np.ndarray, let_up: str = "presses") -> np.ndarray:
    """(F, K, 8) intent labels from the frames' canonical patches (F, K, 8); see the module
    docstring (``let_up``: :func:`pushed`'s)."""
    check_let_up(let_up)
    frames = len(patches)
    has = patches[:, :, 7].max(axis=1) > 0
    labels = empty_patches((frames,))
    contact_frames = np.flatnonzero(has)
    if len(contact_frames) == 0:
        return labels
    complete = grasp_aim(patches)
    if complete is not None:  # the touches before the grasp is complete are part of its approach
        has[contact_frames[0]:complete] = False
        contact_frames = np.flatnonzero(has)
    for t in range(frames):
        ahead = min(t + LOOKAHEAD, frames - 1)
        if has[ahead]:
            labels[t] = pushed(patches[ahead], patches[ahead - 1] if ahead > 0 else None, let_up)
            continue
        future = contact_frames[contact_frames > ahead]
        if len(future):
            j = int(future[0])
            labels[t] = backed_off(shifted(patches[j], -SQUEEZE), j - LOOKAHEAD - t)
        else:
            last = int(contact_frames[contact_frames <= ahead][-1])
            labels[t] = backed_off(patches[last], None)
    return labels
