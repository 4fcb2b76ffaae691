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
* **after the last contact**: the last contact set moved out by ``max`` (let go, back
  off). An episode without contacts gets empty patches.
"""

from __future__ import annotations

import numpy as np

from kite_agents.canonical import canonicalize, empty_patches, shifted
from kite_agents.refine import squeezed

LOOKAHEAD = 2  # frames (0.1 s at 20 Hz)
SQUEEZE = 0.006  # m into the surface
STANDOFF_MAX = 0.08  # m, for the patches of a squeeze (an opposing pair)
POKE_STANDOFF_MAX = 0.08  # m, for the other patches (presses); kept apart so the two can be tuned apart
STANDOFF_RATE = 0.005  # m per frame of time to contact


def backed_off(patches: np.ndarray, frames_to_contact: float | None) -> np.ndarray:
    """Patches (K, 8) moved out along their normals: ``min(max, STANDOFF_RATE * frames)``
    (``None``: the maximum), the maximum being :data:`STANDOFF_MAX` for squeezed patches
    and :data:`POKE_STANDOFF_MAX` for the others."""
    limit = np.where(squeezed(patches), STANDOFF_MAX, POKE_STANDOFF_MAX)
    distance = limit if frames_to_contact is None else np.minimum(limit, STANDOFF_RATE * frames_to_contact)
    out = patches.copy()
    out[:, :3] += out[:, 3:6] * distance[:, None] * out[:, 7:8]
    return out


def frame_patches(points: np.ndarray, normals: np.ndarray, counts: np.ndarray) -> np.ndarray:
    """(F, K, 8) canonical patches of each frame's contact set (padded arrays, ``counts`` rows used)."""
    return np.stack([canonicalize(points[t, :counts[t]], normals[t, :counts[t]]) for t in range(len(counts))])


def episode_labels(patches: np.ndarray) -> np.ndarray:
    """(F, K, 8) intent labels from the frames' canonical patches (F, K, 8); see the module docstring."""
    frames = len(patches)
    has = patches[:, :, 7].max(axis=1) > 0
    labels = empty_patches((frames,))
    contact_frames = np.flatnonzero(has)
    if len(contact_frames) == 0:
        return labels
    for t in range(frames):
        ahead = min(t + LOOKAHEAD, frames - 1)
        if has[ahead]:
            labels[t] = shifted(patches[ahead], -SQUEEZE)
            continue
        future = contact_frames[contact_frames > ahead]
        if len(future):
            j = int(future[0])
            labels[t] = backed_off(shifted(patches[j], -SQUEEZE), j - LOOKAHEAD - t)
        else:
            last = int(contact_frames[contact_frames <= ahead][-1])
            labels[t] = backed_off(patches[last], None)
    return labels
