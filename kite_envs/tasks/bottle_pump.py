"""BottlePump: hold a pump bottle by its neck and work the pump: press the head down and let it up.

Scene: a 0.6 kg bottle standing free on the table - a body (cylinder, 50 mm across, 100 mm
tall), a neck (24 mm across, 50 mm tall) and a pump head (36 mm across, with a nozzle) on
a slide joint along the bottle's axis: 15 mm of travel, spring 180 N/m preloaded to
1.5 N (4.2 N at the bottom), the figures of a lotion pump. Per episode: the bottle's
centre uniform within +-10 cm of the table centre, yaw (nozzle direction) uniform. The
pump head is flagged in ``point_features``.

The bottle is *held* while the robot touches its body or neck (not the head) from
opposite sides: among the contacts on body and neck, two whose horizontal normals are at
least 120 degrees apart. A link within 1 mm of body or neck counts as touching them (MuJoCo
reports such pairs through the geoms' margin and equal gap, which exert no force): stiff
contacts sliding on each other chatter at the physics step, touching and separating by
micrometres, and a hold must not flicker with them; for the same reason a hold that lapses
for a single control step (50 ms) and is back at the next is not broken. Success is one complete stroke while held: the head is pressed
down >= 80 % of its travel and then let back up to <= 20 %, the hold unbroken from the
moment the head first passes 20 % until it is back up, and the bottle upright (tilt <= 15
degrees) throughout. (The bottle stays on the table: a rigid stick fixed to a gripper
cannot press a head that its own jaws hold off the table, since stick, jaws and bottle
would move as one.) Failure: the bottle tilts past 45 degrees or leaves the table.

Who can do it: a robot needs at least three separately moving parts (fingers, jaws, a
stick fixed to the body; :func:`kite_envs.embodiments.analysis.moving_sides`), two to hold
and one to press; a parallel-jaw gripper has two however many linkage bars move with its
jaws, so its ``BottlePump`` id is not registered (:meth:`BottlePump.refusal`).

Dense reward in [0, 1]: 0.3 * hold + 0.2 * reach (exp(-d / 5 cm), d from the nearest
robot link origin to the head) + 0.5 * (press / 80 % while held), times the bottle's
uprightness (cosine of its tilt); 1.0 once the stroke is complete.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np

from kite_envs.contacts import ContactSet
from kite_envs.embodiments.analysis import moving_sides
from kite_envs.embodiments.base import Embodiment
from kite_envs.scene import OBJECT_CONAFFINITY, OBJECT_CONTYPE, TABLE_HALF
from kite_envs.tasks.base import (OBJ, HoldAndPress, HoldGoal, KeepOut, PressGoal, Task, TaskStatus, body_z_axis,
                                  off_table, reach, yaw_quat)

BOTTLE_RADIUS, BOTTLE_HALF_HEIGHT, BOTTLE_MASS = 0.025, 0.05, 0.6
NECK_RADIUS, NECK_HALF = 0.012, 0.025
HEAD_RADIUS, HEAD_HALF = 0.018, 0.008
TRAVEL = 0.015  # m
STIFFNESS, PRELOAD = 180.0, 1.5  # N/m, N
# kg: the pump's moving mass as its joint sees it (head, piston, spring and the liquid
# pushed). With the head's 14 g alone, the stop's soft constraint let a 100 N push take it
# 2.0-2.8 mm past its end (kite-bench penetration, MuJoCo 4.2.0); with 50 g, at most 1.1 mm.
# (0.1 kg: 0.4 mm, but the heavier head's knock at the stop broke the Barrett hand's hold
# in 2 of 103 expert episodes.)
PUMP_ARMATURE = 0.05
PRESSED, RELEASED = 0.8, 0.2  # fractions of travel
HOLD_SPREAD = math.radians(120)  # the hold's contact normals must be this far apart (horizontally)
TOUCH_GAP = 0.001  # m: a robot link this close to the body or neck touches it, for the hold
HOLD_LAPSE_STEPS = 1  # control steps a hold may go without its opposite touches and stay unbroken
UPRIGHT_TILT, FAIL_TILT = math.radians(15), math.radians(45)
POS_RANGE = 0.10  # m
PLASTIC_FRICTION = 0.6
MIN_MOVING_PARTS = 3


def holds(contacts: ContactSet, geoms: np.ndarray) -> bool:
    """True when ``contacts`` (with their near-touches within :data:`TOUCH_GAP`) meet ``geoms``
    from opposite sides: two of them with horizontal normal directions at least
    :data:`HOLD_SPREAD` apart."""
    normals = contacts.normals[np.isin(contacts.object_geoms, geoms)]
    if contacts.near is not None:
        normals = np.concatenate([normals, contacts.near.normals[np.isin(contacts.near.object_geoms, geoms)]])
    if len(normals) < 2:
        return False
    horizontal = normals[:, :2]
    length = np.linalg.norm(horizontal, axis=1)
    horizontal = horizontal[length > 0.3] / length[length > 0.3, None]  # normals within ~70 deg of horizontal
    if len(horizontal) < 2:
        return False
    return bool((horizontal @ horizontal.T).min() <= math.cos(HOLD_SPREAD))


class BottlePump(Task):
    name = "BottlePump"
    horizon = 200  # 10 s
    feature_names = ("pump_head",)

    def refusal(self, embodiment: Embodiment) -> str:
        parts = moving_sides(embodiment)
        if parts < MIN_MOVING_PARTS:
            return (f"BottlePump needs a robot with at least {MIN_MOVING_PARTS} separately moving parts (fingers, "
                    f"jaws, a stick fixed to the body: two to hold the bottle's neck from opposite sides, one to "
                    f"press its pump); {embodiment.name} has {parts}")
        return ""

    def build(self, scene: mujoco.MjSpec) -> None:
        rgba = [0.3, 0.55, 0.8, 1]
        bottle = scene.worldbody.add_body(name=OBJ + "bottle", pos=[0, 0, BOTTLE_HALF_HEIGHT])
        bottle.add_freejoint(name=OBJ + "bottle_joint")
        # Plastic: its friction (0.6) decides every contact with the bottle (priority 1), so rubber
        # pads on the neck grip like rubber on plastic, not rubber on rubber.
        kw = dict(contype=OBJECT_CONTYPE, conaffinity=OBJECT_CONAFFINITY, friction=[PLASTIC_FRICTION, 0.005, 0.0001],
                  priority=1)
        near = dict(margin=TOUCH_GAP, gap=TOUCH_GAP)  # near-touches reported, no force (see holds)
        bottle.add_geom(name=OBJ + "bottle_body", type=mujoco.mjtGeom.mjGEOM_CYLINDER,
                        size=[BOTTLE_RADIUS, BOTTLE_HALF_HEIGHT, 0], mass=BOTTLE_MASS, rgba=rgba, **kw, **near)
        neck_z = BOTTLE_HALF_HEIGHT + NECK_HALF
        bottle.add_geom(name=OBJ + "bottle_neck", type=mujoco.mjtGeom.mjGEOM_CYLINDER,
                        size=[NECK_RADIUS, NECK_HALF, 0], pos=[0, 0, neck_z], mass=0.01, rgba=rgba, **kw, **near)
        head_z = neck_z + NECK_HALF + TRAVEL + HEAD_HALF  # head centre at rest, bottle frame
        head = bottle.add_body(name=OBJ + "pump_head", pos=[0, 0, head_z])
        head.add_joint(name=OBJ + "pump_joint", type=mujoco.mjtJoint.mjJNT_SLIDE, axis=[0, 0, 1],
                       range=[-TRAVEL, 0.0], limited=mujoco.mjtLimited.mjLIMITED_TRUE, stiffness=STIFFNESS,
                       springref=PRELOAD / STIFFNESS, damping=1.0, armature=PUMP_ARMATURE)
        white = [0.95, 0.95, 0.95, 1]
        head.add_geom(name=OBJ + "pump_head", type=mujoco.mjtGeom.mjGEOM_CYLINDER, size=[HEAD_RADIUS, HEAD_HALF, 0],
                      mass=0.01, rgba=white, **kw)
        head.add_geom(name=OBJ + "pump_nozzle", type=mujoco.mjtGeom.mjGEOM_BOX, size=[0.012, 0.004, 0.004],
                      pos=[HEAD_RADIUS + 0.01, 0, HEAD_HALF - 0.004], mass=0.002, rgba=white, **kw)
        head.add_geom(name=OBJ + "pump_stem", type=mujoco.mjtGeom.mjGEOM_CYLINDER, size=[0.005, TRAVEL / 2, 0],
                      pos=[0, 0, -HEAD_HALF - TRAVEL / 2], mass=0.002, rgba=white, **kw)

    def bind(self, model: mujoco.MjModel) -> None:
        self._bottle = model.body(OBJ + "bottle").id
        self._head = model.body(OBJ + "pump_head").id
        self._qadr = model.jnt_qposadr[model.joint(OBJ + "bottle_joint").id]
        self._pump_qadr = model.jnt_qposadr[model.joint(OBJ + "pump_joint").id]
        self._head_geoms = np.array([g for g in range(model.ngeom) if model.geom_bodyid[g] == self._head])
        self._hold_geoms = np.array([model.geom(OBJ + "bottle_body").id, model.geom(OBJ + "bottle_neck").id])
        self._stroke = "ready"
        self._lapse, self._was_held = 0, False

    def progress(self) -> int:
        """Stages of the stroke completed, as of the last :meth:`evaluate`: 0 until the head is
        pressed >= 80 % while held, 1 until it is let back up, 2 once the stroke is done. A stroke
        broken off starts again at 0, so a replay waiting for a slower robot waits at the source's
        press (holding and pressing) and then at its let-up."""
        return {"pressed": 1, "done": 2}.get(self._stroke, 0)

    def feature_geoms(self, model: mujoco.MjModel) -> list[np.ndarray]:
        return [self._head_geoms]

    def reset(self, model: mujoco.MjModel, data: mujoco.MjData, rng: np.random.Generator) -> None:
        xy = rng.uniform(-POS_RANGE, POS_RANGE, size=2)
        yaw = rng.uniform(-np.pi, np.pi)
        data.qpos[self._qadr:self._qadr + 3] = [xy[0], xy[1], BOTTLE_HALF_HEIGHT]
        data.qpos[self._qadr + 3:self._qadr + 7] = yaw_quat(yaw)
        self._stroke = "ready"
        self._lapse, self._was_held = 0, False

    def press_fraction(self, data: mujoco.MjData) -> float:
        """How far the head is down, as a fraction of its travel (0 = rest, 1 = bottom)."""
        return min(max(-float(data.qpos[self._pump_qadr]) / TRAVEL, 0.0), 1.0)

    def tilt(self, data: mujoco.MjData) -> float:
        """Angle between the bottle's axis and world z, radians."""
        return math.acos(min(max(float(data.xmat[self._bottle, 8]), -1.0), 1.0))  # xmat[2, 2]: z of its z axis

    def evaluate(self, model: mujoco.MjModel, data: mujoco.MjData, contacts: ContactSet,
                 robot_bodies: np.ndarray) -> TaskStatus:
        press, tilt = self.press_fraction(data), self.tilt(data)
        touching = holds(contacts, self._hold_geoms)
        self._lapse = 0 if touching else self._lapse + 1
        held = touching or (self._was_held and self._lapse <= HOLD_LAPSE_STEPS)
        self._was_held = held
        upright = tilt <= UPRIGHT_TILT
        # The stroke: ready -> started (head past RELEASED while held) -> pressed (past PRESSED) -> done
        # (back to RELEASED). A broken hold or a tilt starts over, once the head is back up.
        stroke, up = self._stroke, press <= RELEASED
        if stroke != "done":
            if not (held and upright):
                stroke = "ready" if up else "interrupted"
            elif stroke in ("ready", "interrupted"):
                stroke = "ready" if up else ("started" if stroke == "ready" else "interrupted")
            elif stroke == "started":
                stroke = "pressed" if press >= PRESSED else ("ready" if up else "started")
            elif stroke == "pressed" and up:
                stroke = "done"
        self._stroke = stroke
        pos = data.xpos[self._bottle].copy()
        left = off_table(pos, TABLE_HALF, 0.0)
        tipped = tilt > FAIL_TILT
        head_pos = data.xpos[self._head].copy()
        success = self._stroke == "done"
        pressing = min(1.0, press / PRESSED) if held else 0.0
        dense = 1.0 if success else (0.3 * held + 0.2 * reach(data, robot_bodies, head_pos)
                                     + 0.5 * pressing) * max(0.0, math.cos(tilt))
        state = {"object_pos": pos, "object_quat": data.xquat[self._bottle].copy(), "pump_press": press,
                 "pump_head_pos": head_pos, "tilt": tilt, "held": held, "stroke": self._stroke}
        reason = "bottle tipped over" if tipped else ("bottle left the table" if left else "")
        return TaskStatus(success=success, failure=tipped or left, dense_reward=float(dense), state=state,
                          failure_reason=reason)

    def expert_goals(self, model: mujoco.MjModel, data: mujoco.MjData) -> list[HoldAndPress]:
        base = data.xpos[self._bottle]
        axis = body_z_axis(data, self._bottle)
        neck_centre = base + axis * (BOTTLE_HALF_HEIGHT + NECK_HALF)
        head = data.xpos[self._head]
        top = head + body_z_axis(data, self._head) * HEAD_HALF
        heading = data.xmat[self._bottle].reshape(3, 3)[:, 0]  # the nozzle's direction
        yaw = float(np.arctan2(heading[1], heading[0]))
        nozzle = head + heading * (HEAD_RADIUS + 0.01) + axis * (HEAD_HALF - 0.004)
        hold = HoldGoal(centre=neck_centre, radius=NECK_RADIUS, half_height=NECK_HALF)
        press = PressGoal(point=top, radius=HEAD_RADIUS, travel=TRAVEL + 0.003, yaw=yaw, release=True)
        keep_out = (KeepOut(base.copy(), BOTTLE_RADIUS, BOTTLE_HALF_HEIGHT),
                    KeepOut(head.copy(), HEAD_RADIUS, HEAD_HALF),
                    KeepOut(nozzle, 0.012, 0.004))
        return [HoldAndPress(hold=hold, press=press, yaw=yaw, keep_out=keep_out)]

    def object_centre(self, data: mujoco.MjData) -> np.ndarray:
        return data.xpos[self._bottle].copy()
