"""Gripper: a parallel-jaw gripper with Robotiq 2F-85 figures on the floating wrist.

Figures (public 2F-85 datasheet): stroke 0-85 mm, two pads 22 mm wide, mass about
0.9 kg, grip force 20-235 N. One actuated finger joint, ``finger_joint``, is the
closing travel of each jaw in metres: 0 = fully open (85 mm between the pads),
0.0425 = closed. The second jaw mirrors the first through a joint equality, as one
motor drives both jaws on the real gripper. The servo saturates at 100 N per jaw,
inside the datasheet's grip-force range.

Hand frame: jaws along +z from the housing, closing along x.
"""

from __future__ import annotations

import mujoco

from kite_envs.embodiments.base import Embodiment
from kite_envs.embodiments.parts import PAD_RGBA, add_collision_geom, set_box_inertia
from kite_envs.embodiments.wrist import add_position_actuator, finish_robot_spec, hand_mount, new_robot_spec

STROKE = 0.085  # m, pad-to-pad opening when fully open
PAD_HALF = (0.004, 0.011, 0.0175)  # m: 8 mm thick, 22 mm wide, 35 mm tall
GRIP_FORCE = 100.0  # N, servo saturation per jaw
HOUSING_HALF = (0.045, 0.03, 0.04)
_BOX = mujoco.mjtGeom.mjGEOM_BOX
PAD_FRICTION = (1.2, 0.005, 0.0001)


def add_parallel_jaw(parent: mujoco.MjsBody | mujoco.MjsFrame, spec: mujoco.MjSpec, prefix: str = "") -> None:
    """Housing + two mirrored jaws under ``parent`` (hand frame, jaws along +z), one actuator.

    Shared with the Composite embodiment. Joint names: ``{prefix}finger_joint`` (actuated)
    and ``{prefix}right_finger_joint`` (coupled).
    """
    housing = parent.add_body(name=f"{prefix}gripper_base")
    set_box_inertia(housing, 0.8, HOUSING_HALF, center=(0, 0, HOUSING_HALF[2]))
    add_collision_geom(housing, _BOX, HOUSING_HALF, pos=(0, 0, HOUSING_HALF[2]), name=f"{prefix}housing")
    jaw_z = 2 * HOUSING_HALF[2]
    for side, sign in (("left", -1.0), ("right", 1.0)):
        # Jaw frame: origin on the pad's contact face; +x of the left jaw points at the other jaw.
        jaw = housing.add_body(name=f"{prefix}{side}_jaw", pos=[sign * STROKE / 2, 0, jaw_z])
        set_box_inertia(jaw, 0.05, (0.01, 0.012, 0.026), center=(sign * 0.01, 0, 0.026))
        joint = f"{prefix}finger_joint" if side == "left" else f"{prefix}right_finger_joint"
        jaw.add_joint(name=joint, type=mujoco.mjtJoint.mjJNT_SLIDE, axis=[-sign, 0, 0],
                      range=[0.0, STROKE / 2], limited=mujoco.mjtLimited.mjLIMITED_TRUE,
                      damping=10.0, armature=0.01)
        add_collision_geom(jaw, _BOX, (0.006, 0.012, 0.0175), pos=(sign * 0.014, 0, 0.0175),
                           name=f"{prefix}{side}_finger")
        pad = add_collision_geom(jaw, _BOX, PAD_HALF, pos=(sign * PAD_HALF[0], 0, 0.035),
                                 rgba=PAD_RGBA, name=f"{prefix}{side}_pad")
        pad.friction = list(PAD_FRICTION)
    spec.add_equality(type=mujoco.mjtEq.mjEQ_JOINT, name=f"{prefix}jaw_mirror",
                      name1=f"{prefix}right_finger_joint", name2=f"{prefix}finger_joint",
                      data=[0, 1, 0, 0, 0] + [0] * 7)
    add_position_actuator(spec, f"{prefix}finger_joint", kp=2000.0, force_limit=GRIP_FORCE,
                          ctrl_range=(0.0, STROKE / 2))


def build_spec() -> mujoco.MjSpec:
    """Fresh spec of the Gripper on the floating wrist."""
    spec, wrist = new_robot_spec("kite_gripper")
    add_parallel_jaw(hand_mount(wrist), spec)
    return finish_robot_spec(spec)


def make() -> Embodiment:
    return Embodiment("Gripper", build_spec, description="parallel jaw, Robotiq 2F-85 figures")
