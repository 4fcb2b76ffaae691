"""Bring-your-own robot: a URDF or MJCF hand/gripper becomes an embodiment.

The file is checked before MuJoCo sees it, so problems are reported against the
file: malformed XML, a root element that is neither ``<robot>`` (URDF) nor
``<mujoco>`` (MJCF), mesh/include files that are missing or lie outside the file's
folder (``package://`` URIs are not resolvable here), no hinge or slide joints,
implausible sizes (the suite works in metres).

What is done to the robot:
- its root body goes onto the floating wrist (its +z axis is taken to be the finger
  direction, as for the built-in hands), a floating root joint is dropped;
- URDF ``<mimic>`` joints become joint equalities (coupled joints);
- every other hinge/slide joint without an actuator gets a position servo
  (gain ``SERVO_KP``, force limit from the URDF effort or ``DEFAULT_FORCE``);
- continuous joints are limited to [-pi, pi];
- collision geoms follow the suite's robot contact settings (touch objects, not
  each other).
"""

from __future__ import annotations

import math
import re
import xml.etree.ElementTree as ET
from pathlib import Path

import mujoco
import numpy as np

from kite_envs.embodiments.base import Embodiment
from kite_envs.embodiments.parts import ROBOT_CONAFFINITY, ROBOT_CONTYPE
from kite_envs.embodiments.wrist import add_position_actuator, attach_hand, finish_robot_spec, new_robot_spec

SERVO_KP = {int(mujoco.mjtJoint.mjJNT_HINGE): 3.0, int(mujoco.mjtJoint.mjJNT_SLIDE): 1000.0}  # N*m/rad, N/m
DEFAULT_FORCE = {int(mujoco.mjtJoint.mjJNT_HINGE): 2.0, int(mujoco.mjtJoint.mjJNT_SLIDE): 100.0}  # N*m, N
MAX_EXTENT = 1.0  # m: no hand or gripper part is larger
_NAME = re.compile(r"^[A-Za-z][A-Za-z0-9]*$")


_NO_JOINTS = ("no actuatable joints (URDF revolute/continuous/prismatic, MJCF hinge/slide) - "
              "a hand or gripper needs at least one")


class RobotFileError(ValueError):
    """A robot file cannot become an embodiment; the message names the file and the problem."""


def default_name(path: str | Path) -> str:
    """Embodiment name from a file name: ``three_finger_hand.urdf`` -> ``ThreeFingerHand``."""
    parts = re.split(r"[^A-Za-z0-9]+", Path(path).stem)
    name = "".join(p[:1].upper() + p[1:] for p in parts if p)
    return name if _NAME.match(name) else "Robot" + name


def check_name(name: str) -> str:
    if not _NAME.match(name):
        raise ValueError(f"embodiment name {name!r} must be letters and digits, starting with a letter "
                         "(it becomes part of env ids like KITE/CubePick-<Name>-v0)")
    return name


def load_robot_file(path: str | Path, name: str | None = None) -> Embodiment:
    """An :class:`Embodiment` from a URDF (``.urdf``) or MJCF (``.xml``/``.mjcf``) file.

    Raises:
        RobotFileError: with the file and the problem named.
    """
    path = Path(path).expanduser().resolve()
    name = check_name(name or default_name(path))
    fmt = _check_file(path)
    couplings = _urdf_mimics(path) if fmt == "urdf" else []
    try:
        source = _load_urdf(path) if fmt == "urdf" else mujoco.MjSpec.from_file(str(path))
    except Exception as err:  # MuJoCo reports parse errors as ValueError/Exception
        raise RobotFileError(f"{path}: MuJoCo cannot load it: {err}") from err
    # The file is read once; every spec() is built from that copy. Building once here
    # also makes errors surface at registration, not later inside an env.
    build = lambda: _build_spec(path, source.copy(), name, couplings)  # noqa: E731
    try:
        embodiment = Embodiment(name, build, description=f"imported from {path.name}")
    except RobotFileError:
        raise
    except ValueError as err:
        raise RobotFileError(f"{path}: {err}") from err
    embodiment.source = path
    if embodiment.num_joints == 6:
        raise RobotFileError(f"{path}: {_NO_JOINTS}")
    _check_extent(path, embodiment)
    return embodiment


# ----------------------------------------------------------------------------- checks
def _check_file(path: Path) -> str:
    if not path.is_file():
        raise RobotFileError(f"{path}: no such robot file")
    try:
        root = ET.parse(path).getroot()
    except ET.ParseError as err:
        raise RobotFileError(f"{path}: malformed XML ({err})") from err
    if root.tag == "robot":
        fmt = "urdf"
        refs = [(m.get("filename", ""), "mesh") for m in root.iter("mesh")]
    elif root.tag == "mujoco":
        fmt = "mjcf"
        compiler = root.find("compiler")
        meshdir = (compiler.get("meshdir") or compiler.get("assetdir") or "") if compiler is not None else ""
        refs = [(str(Path(meshdir) / m.get("file")), "mesh") for m in root.iter("mesh") if m.get("file")]
        refs += [(i.get("file", ""), "include") for i in root.iter("include")]
    else:
        raise RobotFileError(f"{path}: root element <{root.tag}> is neither <robot> (URDF) nor <mujoco> (MJCF)")
    for ref, kind in refs:
        _check_reference(path, ref, kind)
    joint_types = [j.get("type", "hinge" if fmt == "mjcf" else "") for j in root.iter("joint")]
    movable = {"revolute", "continuous", "prismatic", "hinge", "slide", "ball", "free"}
    if not any(t in movable for t in joint_types) and not root.findall(".//include"):
        raise RobotFileError(f"{path}: {_NO_JOINTS}")
    return fmt


def _check_reference(path: Path, ref: str, kind: str) -> None:
    if not ref:
        raise RobotFileError(f"{path}: a <{kind}> element has no file name")
    if "://" in ref:
        raise RobotFileError(f"{path}: {kind} '{ref}' is a URI; use a path relative to the robot file")
    folder = path.parent
    target = (folder / ref).resolve()
    if Path(ref).is_absolute() or not target.is_relative_to(folder):
        raise RobotFileError(f"{path}: {kind} file '{ref}' lies outside the robot file's folder {folder}")
    if not target.is_file():
        raise RobotFileError(f"{path}: {kind} file '{ref}' not found (looked for {target})")


def _check_extent(path: Path, embodiment: Embodiment) -> None:
    model = embodiment.model
    for g in range(model.ngeom):
        if model.geom_rbound[g] > MAX_EXTENT:
            raise RobotFileError(
                f"{path}: geom '{model.geom(g).name or g}' of body '{model.body(model.geom_bodyid[g]).name}' "
                f"is {2 * model.geom_rbound[g]:.3g} m across; sizes are in metres and no hand part "
                f"exceeds {MAX_EXTENT} m")
    reach = np.abs(embodiment.template.points).max()
    if not np.isfinite(reach):
        raise RobotFileError(f"{path}: geometry has non-finite coordinates")


def _urdf_mimics(path: Path) -> list[tuple[str, str, float, float]]:
    """(follower, leader, multiplier, offset) for each URDF ``<mimic>``."""
    root = ET.parse(path).getroot()
    out = []
    for joint in root.iter("joint"):
        mimic = joint.find("mimic")
        if mimic is not None:
            out.append((joint.get("name"), mimic.get("joint"), float(mimic.get("multiplier", 1.0)),
                        float(mimic.get("offset", 0.0))))
    return out


# ----------------------------------------------------------------------------- building
def _load_urdf(path: Path) -> mujoco.MjSpec:
    """Parse a URDF keeping its root link as a body (MuJoCo would otherwise fuse it into
    the world) and its mesh paths relative to the file (MuJoCo would strip folders)."""
    root = ET.parse(path).getroot()
    for old in root.findall("mujoco"):
        root.remove(old)
    extension = ET.SubElement(root, "mujoco")
    ET.SubElement(extension, "compiler", fusestatic="false", strippath="false", discardvisual="true",
                  meshdir=str(path.parent))
    return mujoco.MjSpec.from_string(ET.tostring(root, encoding="unicode"))


def _build_spec(path: Path, child: mujoco.MjSpec, name: str,
                mimics: list[tuple[str, str, float, float]]) -> mujoco.MjSpec:
    try:
        child.compile()
    except Exception as err:  # MuJoCo reports parse and compile errors as ValueError/Exception
        raise RobotFileError(f"{path}: MuJoCo cannot load it: {err}") from err
    roots = [b for b in child.worldbody.bodies]
    if len(roots) != 1:
        raise RobotFileError(f"{path}: expected one root body (the hand's base link), found "
                             f"{[b.name for b in roots] or 'none'}")
    root = roots[0]
    for joint in list(root.joints):
        if joint.type == mujoco.mjtJoint.mjJNT_FREE:
            child.delete(joint)
    for joint in child.joints:
        if joint.type in (mujoco.mjtJoint.mjJNT_BALL, mujoco.mjtJoint.mjJNT_FREE):
            raise RobotFileError(f"{path}: joint '{joint.name}' is a {joint.type.name}; only hinge/revolute "
                                 "and slide/prismatic joints are supported")
        if joint.limited != mujoco.mjtLimited.mjLIMITED_TRUE or joint.range[0] >= joint.range[1]:
            joint.limited = mujoco.mjtLimited.mjLIMITED_TRUE
            if joint.range[0] >= joint.range[1]:
                joint.range = [-math.pi, math.pi]
    existing_eq = {e.name1 for e in child.equalities if e.type == mujoco.mjtEq.mjEQ_JOINT}
    for follower, leader, multiplier, offset in mimics:
        if follower not in existing_eq:
            child.add_equality(type=mujoco.mjtEq.mjEQ_JOINT, name=f"mimic_{follower}", name1=follower,
                               name2=leader, data=[offset, multiplier, 0, 0, 0] + [0] * 7)
    for geom in child.geoms:
        if geom.contype or geom.conaffinity:
            geom.contype, geom.conaffinity = ROBOT_CONTYPE, ROBOT_CONAFFINITY
    followers = {e.name1 for e in child.equalities if e.type == mujoco.mjtEq.mjEQ_JOINT}
    driven = {a.target for a in child.actuators}
    to_actuate = [j for j in child.joints if j.name not in followers and j.name not in driven]

    spec, wrist = new_robot_spec(f"kite_{name}")
    attach_hand(spec, wrist, root)
    for joint in to_actuate:
        kind = int(joint.type)
        force = float(joint.actfrcrange[1]) if joint.actfrclimited != mujoco.mjtLimited.mjLIMITED_FALSE else 0.0
        if joint.damping[0] <= 0:
            spec.joint(joint.name).damping = [0.05 if kind == int(mujoco.mjtJoint.mjJNT_HINGE) else 5.0, 0, 0]
        add_position_actuator(spec, joint.name, kp=SERVO_KP[kind], force_limit=force or DEFAULT_FORCE[kind],
                              ctrl_range=tuple(spec.joint(joint.name).range))
    return finish_robot_spec(spec)
