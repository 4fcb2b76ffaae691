"""WujiHand: the Wuji hand (right), 5 fingers x 4 directly driven revolute joints.

Kinematics, joint ranges, link masses, force limits and position-servo gains are the
published figures shipped in ``data/wuji_hand_right.json`` (body offsets in metres
relative to the parent, quaternions w,x,y,z, ranges in radians, force limits in N*m).
The geometry is ours: a capsule along each link offset, a fingertip pad at the
published tip offset, and a box palm around the finger bases.

Hand frame (the palm link): fingers along +z, flexion towards +x (the palm side).
"""

from __future__ import annotations

import json
from functools import lru_cache
from importlib import resources
from typing import Any

import mujoco
import numpy as np

from kite_envs.embodiments.base import Embodiment
from kite_envs.embodiments.parts import (PAD_RGBA, add_collision_geom, capsule_between, segment_inertia,
                                         set_box_inertia)
from kite_envs.embodiments.wrist import add_position_actuator, finish_robot_spec, hand_mount, new_robot_spec

LINK_RADIUS = 0.0085  # m
TIP_RADIUS = 0.009  # m, fingertip pad sphere
PALM_HALF = (0.011, 0.045, 0.042)  # m
PALM_CENTER = (-0.002, -0.003, 0.045)
JOINT_DAMPING = 0.02  # N*m*s/rad, as the published kv
JOINT_ARMATURE = 0.002


@lru_cache(maxsize=None)
def figures() -> dict[str, Any]:
    """The published Wuji figures (parsed ``wuji_hand_right.json``)."""
    text = resources.files("kite_envs.embodiments").joinpath("data/wuji_hand_right.json").read_text()
    return json.loads(text)


def add_wuji_finger(parent: mujoco.MjsBody | mujoco.MjsFrame, spec: mujoco.MjSpec, finger: int,
                    prefix: str = "", base_pos=None, base_quat=None) -> None:
    """Add Wuji finger ``finger`` (1 = thumb ... 5 = little) under ``parent`` with its actuators.

    ``base_pos``/``base_quat`` replace the published mount of the first link (used by
    the Composite embodiment, which carries one Wuji finger beside a parallel jaw).
    """
    chain = [b for b in figures()["bodies"] if b["body"].startswith(f"right_finger{finger}_")]
    children = {b["parent"]: b for b in chain}
    body = parent
    for k, link in enumerate(chain):
        pos = base_pos if (k == 0 and base_pos is not None) else link["pos"]
        quat = base_quat if (k == 0 and base_quat is not None) else link["quat_wxyz"]
        name = prefix + link["body"].removeprefix("right_")
        body = body.add_body(name=name, pos=list(pos), quat=list(quat))
        joint = link["joint"]
        joint_name = prefix + joint["name"].removeprefix("right_")
        body.add_joint(name=joint_name, type=mujoco.mjtJoint.mjJNT_HINGE, axis=joint["axis"],
                       range=joint["range"], limited=mujoco.mjtLimited.mjLIMITED_TRUE,
                       damping=JOINT_DAMPING, armature=JOINT_ARMATURE)
        child = children.get(link["body"])
        end = np.array(child["pos"]) if child else np.array(link["fingertip_offset"])
        if child is None:  # distal link: phalanx up to the pad, pad sphere at the tip offset
            stem_end = end - np.array([0, 0, TIP_RADIUS * 0.5])
            capsule_between(body, [0, 0, 0], stem_end, LINK_RADIUS * 0.9)
            add_collision_geom(body, mujoco.mjtGeom.mjGEOM_SPHERE, [TIP_RADIUS], pos=end - [0, 0, TIP_RADIUS * 0.4],
                               rgba=PAD_RGBA, name=f"{name}_pad")
        else:
            capsule_between(body, [0, 0, 0], end, LINK_RADIUS)
        segment_inertia(body, link["mass"], [0, 0, 0], end, LINK_RADIUS)
        pa = joint["position_actuator"]
        add_position_actuator(spec, joint_name, kp=pa["kp"], kv=pa["kv"], force_limit=joint["force_limit"],
                              ctrl_range=tuple(joint["range"]))


def build_spec() -> mujoco.MjSpec:
    """Fresh spec of the Wuji hand on the floating wrist."""
    spec, wrist = new_robot_spec("kite_wuji_hand")
    palm = hand_mount(wrist).add_body(name="palm_link")
    set_box_inertia(palm, figures()["palm_mass"], PALM_HALF, center=PALM_CENTER)
    add_collision_geom(palm, mujoco.mjtGeom.mjGEOM_BOX, PALM_HALF, pos=PALM_CENTER, name="palm")
    for finger in range(1, 6):
        add_wuji_finger(palm, spec, finger)
    return finish_robot_spec(spec)


def make() -> Embodiment:
    return Embodiment("WujiHand", build_spec, description="Wuji hand, 5 fingers x 4 joints, each driven")
