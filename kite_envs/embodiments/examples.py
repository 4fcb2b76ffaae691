"""Example robot files, written on demand: small hands and grippers of primitives (and
one STL mesh), in the conventions real robot files use.

Used by the tests, the benchmarks and the "bring your own robot" tutorial:

>>> from kite_envs.embodiments.examples import three_finger_urdf
>>> path = three_finger_urdf(Path("/tmp"))   # writes /tmp/three_finger_hand.urdf
>>> kite_envs.register_embodiment(path)      # -> embodiment "ThreeFingerHand"

- :func:`three_finger_urdf`: three fingers x 2 revolute joints (the distal one a URDF
  ``<mimic>``), fingers along the root link's +z, -z or +x (``finger_axis``);
- :func:`two_jaw_urdf`: a parallel-jaw gripper whose jaws are *closed* at zero (the
  prismatic joint opens them), with an STL palm referenced as a plain relative path, a
  ROS ``package://<pkg>/meshes/...`` path (URDF in ``<pkg>/urdf/``) or a bare
  ``package://meshes/...`` path;
- :func:`arm_with_hand_urdf`: a two-joint arm carrying the three-finger hand, for
  ``root_link="palm"``.

Units: metres, kilograms, radians.
"""

from __future__ import annotations

import math
import struct
from pathlib import Path

_INERTIA = '<inertial><mass value="{m}"/><inertia ixx="{i}" iyy="{i}" izz="{i}" ixy="0" ixz="0" iyz="0"/></inertial>'
_FINGER_AXES = {"+z": None, "-z": "3.14159265359 0 0", "+x": "0 1.57079632679 0"}


def _finger(index: int, angle: float) -> str:
    x, y = 0.03 * math.cos(angle), 0.03 * math.sin(angle)
    yaw = angle
    return f"""
  <link name="f{index}_proximal">
    <inertial><mass value="0.02"/><inertia ixx="1e-6" iyy="1e-6" izz="1e-6" ixy="0" ixz="0" iyz="0"/></inertial>
    <collision><origin xyz="0 0 0.02"/><geometry><cylinder radius="0.008" length="0.04"/></geometry></collision>
  </link>
  <link name="f{index}_distal">
    <inertial><mass value="0.01"/><inertia ixx="1e-6" iyy="1e-6" izz="1e-6" ixy="0" ixz="0" iyz="0"/></inertial>
    <collision><origin xyz="0 0 0.015"/><geometry><box size="0.014 0.014 0.03"/></geometry></collision>
    <collision><origin xyz="0 0 0.032"/><geometry><sphere radius="0.009"/></geometry></collision>
  </link>
  <joint name="f{index}_base" type="revolute">
    <parent link="palm"/><child link="f{index}_proximal"/>
    <origin xyz="{x:.4f} {y:.4f} 0.02" rpy="0 0 {yaw:.4f}"/><axis xyz="0 1 0"/>
    <limit lower="-0.3" upper="1.5" effort="1.5" velocity="3"/>
  </joint>
  <joint name="f{index}_tip" type="revolute">
    <parent link="f{index}_proximal"/><child link="f{index}_distal"/>
    <origin xyz="0 0 0.04"/><axis xyz="0 1 0"/>
    <limit lower="0" upper="1.5" effort="1.0" velocity="3"/>
    <mimic joint="f{index}_base" multiplier="0.8" offset="0.1"/>
  </joint>"""


def _hand_links() -> str:
    fingers = "".join(_finger(i, 2 * math.pi * i / 3) for i in range(3))
    return f"""
  <link name="palm">
    <inertial><mass value="0.2"/><inertia ixx="1e-4" iyy="1e-4" izz="1e-4" ixy="0" ixz="0" iyz="0"/></inertial>
    <collision><origin xyz="0 0 0.01"/><geometry><cylinder radius="0.045" length="0.02"/></geometry></collision>
  </link>{fingers}"""


def three_finger_urdf(folder: Path, name: str = "three_finger_hand.urdf", finger_axis: str = "+z") -> Path:
    """Write a three-finger hand (palm cylinder, 3 fingers x 2 revolute joints, the
    distal joint of each finger mimicking its base joint) and return its path.

    Args:
        folder: where the file goes.
        name: file name.
        finger_axis: ``"+z"`` (the palm is the root link, fingers along its +z), ``"-z"``
            or ``"+x"`` (a root link ``base`` carries the palm turned so that the fingers
            run along the root's -z or +x; the kinematics are otherwise the same).
    """
    if finger_axis not in _FINGER_AXES:
        raise ValueError(f"finger_axis must be one of {sorted(_FINGER_AXES)}, got {finger_axis!r}")
    base = ""
    rpy = _FINGER_AXES[finger_axis]
    if rpy is not None:
        base = f"""
  <link name="base">{_INERTIA.format(m=0.05, i=1e-5)}
    <collision><geometry><box size="0.03 0.03 0.01"/></geometry></collision>
  </link>
  <joint name="base_to_palm" type="fixed"><parent link="base"/><child link="palm"/>
    <origin xyz="0 0 0" rpy="{rpy}"/></joint>"""
    text = f"""<?xml version="1.0"?>
<robot name="three_finger_hand">{base}{_hand_links()}
</robot>
"""
    path = Path(folder) / name
    path.write_text(text)
    return path


def box_stl(half: tuple[float, float, float]) -> bytes:
    """A binary STL (what MuJoCo reads) of a box centred at the origin with half extents
    ``half`` (m): 12 triangles, counter-clockwise seen from outside."""
    hx, hy, hz = half
    v = [(sx * hx, sy * hy, sz * hz) for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]
    # faces as quads of corner indices (index = 4*ix + 2*iy + iz)
    quads = [((0, 1, 3, 2), (-1, 0, 0)), ((4, 6, 7, 5), (1, 0, 0)), ((0, 4, 5, 1), (0, -1, 0)),
             ((2, 3, 7, 6), (0, 1, 0)), ((0, 2, 6, 4), (0, 0, -1)), ((1, 5, 7, 3), (0, 0, 1))]
    out = bytearray(b"kite example box".ljust(80, b" ")) + struct.pack("<I", 12)
    for (a, b, c, d), normal in quads:
        for tri in ((a, b, c), (a, c, d)):
            out += struct.pack("<12fH", *normal, *v[tri[0]], *v[tri[1]], *v[tri[2]], 0)
    return bytes(out)


TWO_JAW_PACKAGE = "two_jaw_description"


def two_jaw_urdf(folder: Path, layout: str = "relative", closed_at_zero: bool = True) -> Path:
    """Write a parallel-jaw gripper with an STL palm and return the URDF's path.

    Jaws: two prismatic joints along the palm's y, the right one a ``<mimic>`` of the
    left; with ``closed_at_zero`` the pads touch at 0 and 0.04 m opens each jaw 4 cm
    (the Franka hand's convention), otherwise 0 is open and 0.04 closes them. Fingers
    run along the root link's +z.

    Args:
        folder: where the files go.
        layout: how the palm mesh is referenced:
            ``"relative"``: ``meshes/palm.stl`` beside ``two_jaw_gripper.urdf``;
            ``"ros"``: a ROS package ``<folder>/two_jaw_description/`` with ``package.xml``,
            ``urdf/two_jaw_gripper.urdf`` and ``meshes/palm.stl``, referenced as
            ``package://two_jaw_description/meshes/palm.stl``;
            ``"bare"``: ``package://meshes/palm.stl``, the mesh folder beside the file.
        closed_at_zero: the jaws' zero is closed (True) or open (False).
    """
    folder = Path(folder)
    if layout == "relative":
        urdf_dir, mesh_dir, ref = folder, folder / "meshes", "meshes/palm.stl"
    elif layout == "ros":
        package = folder / TWO_JAW_PACKAGE
        urdf_dir, mesh_dir = package / "urdf", package / "meshes"
        ref = f"package://{TWO_JAW_PACKAGE}/meshes/palm.stl"
        package.mkdir(parents=True, exist_ok=True)
        (package / "package.xml").write_text(
            f'<?xml version="1.0"?>\n<package format="2"><name>{TWO_JAW_PACKAGE}</name><version>0.1.0</version>'
            "<description>example gripper</description><maintainer email='kite@example.org'>KITE</maintainer>"
            "<license>MIT</license></package>\n")
    elif layout == "bare":
        urdf_dir, mesh_dir, ref = folder, folder / "meshes", "package://meshes/palm.stl"
    else:
        raise ValueError(f"layout must be 'relative', 'ros' or 'bare', got {layout!r}")
    urdf_dir.mkdir(parents=True, exist_ok=True)
    mesh_dir.mkdir(parents=True, exist_ok=True)
    (mesh_dir / "palm.stl").write_bytes(box_stl((0.03, 0.05, 0.02)))
    # Jaw origin: closed_at_zero puts the pad faces together at the centre line at q = 0.
    start = 0.0 if closed_at_zero else 0.04
    axis = 1 if closed_at_zero else -1  # + moves the left jaw away from (closed_at_zero) or toward the centre
    jaws = ""
    for side, sign in (("left", 1), ("right", -1)):
        mimic = '<mimic joint="left_jaw_joint" multiplier="1" offset="0"/>' if side == "right" else ""
        jaws += f"""
  <link name="{side}_jaw">{_INERTIA.format(m=0.05, i=1e-5)}
    <collision><origin xyz="0 {sign * 0.006:.4f} 0.025"/><geometry><box size="0.02 0.012 0.05"/></geometry></collision>
  </link>
  <joint name="{side}_jaw_joint" type="prismatic">
    <parent link="palm"/><child link="{side}_jaw"/>
    <origin xyz="0 {sign * start:.4f} 0.02"/><axis xyz="0 {sign * axis} 0"/>
    <limit lower="0" upper="0.04" effort="40" velocity="0.2"/>{mimic}
  </joint>"""
    text = f"""<?xml version="1.0"?>
<robot name="two_jaw_gripper">
  <link name="palm">{_INERTIA.format(m=0.4, i=3e-4)}
    <collision><geometry><mesh filename="{ref}"/></geometry></collision>
  </link>{jaws}
</robot>
"""
    path = urdf_dir / "two_jaw_gripper.urdf"
    path.write_text(text)
    return path


def arm_with_hand_urdf(folder: Path, name: str = "arm_with_hand.urdf") -> Path:
    """Write a two-joint arm (0.35 m and 0.30 m links) carrying the three-finger hand at
    its ``palm`` link, and return the path: register it with ``root_link="palm"``."""
    arm = f"""
  <link name="arm_base">{_INERTIA.format(m=2.0, i=5e-3)}
    <collision><origin xyz="0 0 0.05"/><geometry><cylinder radius="0.06" length="0.1"/></geometry></collision>
  </link>
  <link name="upper_arm">{_INERTIA.format(m=1.5, i=2e-2)}
    <collision><origin xyz="0 0 0.175"/><geometry><cylinder radius="0.04" length="0.35"/></geometry></collision>
  </link>
  <link name="forearm">{_INERTIA.format(m=1.0, i=1e-2)}
    <collision><origin xyz="0 0 0.15"/><geometry><cylinder radius="0.035" length="0.3"/></geometry></collision>
  </link>
  <joint name="shoulder" type="revolute"><parent link="arm_base"/><child link="upper_arm"/>
    <origin xyz="0 0 0.1"/><axis xyz="0 1 0"/><limit lower="-2" upper="2" effort="50" velocity="2"/></joint>
  <joint name="elbow" type="revolute"><parent link="upper_arm"/><child link="forearm"/>
    <origin xyz="0 0 0.35"/><axis xyz="0 1 0"/><limit lower="-2" upper="2" effort="30" velocity="2"/></joint>
  <joint name="wrist_flange" type="fixed"><parent link="forearm"/><child link="palm"/>
    <origin xyz="0 0 0.3"/></joint>"""
    text = f"""<?xml version="1.0"?>
<robot name="arm_with_hand">{arm}{_hand_links()}
</robot>
"""
    path = Path(folder) / name
    path.write_text(text)
    return path


def pybullet_data_dir() -> Path | None:
    """The folder of pybullet's robot files (``pip install -e ".[robots]"``), or None when
    the package is not installed (found without importing pybullet itself)."""
    import importlib.util

    spec = importlib.util.find_spec("pybullet_data")
    return Path(spec.submodule_search_locations[0]) if spec is not None and spec.submodule_search_locations else None


def corpus(folder: Path) -> dict[str, tuple[Path, dict]]:
    """The imported robots the docs' table lists: name -> (robot file, import options).

    Third-party files from ``pybullet_data`` (left out when pybullet is not installed)
    and example files written into ``folder``: ``PandaHand`` (arm + hand, bare
    ``package://``, closed-at-zero jaws), ``XarmGripper`` (ROS ``package://``, arm +
    gripper), ``Pr2Gripper`` (fingers along +x, closed at zero), ``TwoJawClosed`` (a ROS
    package layout, closed at zero), ``TriMinusZ`` (fingers along -z), ``ArmHand`` (a
    two-joint arm carrying the three-finger hand, mounted at its ``palm``)."""
    folder = Path(folder)
    robots: dict[str, tuple[Path, dict]] = {}
    data = pybullet_data_dir()
    if data is not None:
        robots["PandaHand"] = (data / "franka_panda" / "panda.urdf",
                               {"root_link": "panda_hand", "inertia_from_geometry": True})
        robots["XarmGripper"] = (data / "xarm" / "xarm6_with_gripper.urdf", {"root_link": "xarm_gripper_base_link"})
        robots["Pr2Gripper"] = (data / "pr2_gripper.urdf", {"inertia_from_geometry": True})
    (folder / "two_jaw").mkdir(parents=True, exist_ok=True)
    robots["TwoJawClosed"] = (two_jaw_urdf(folder / "two_jaw", layout="ros"), {})
    robots["TriMinusZ"] = (three_finger_urdf(folder, "tri_minus_z.urdf", finger_axis="-z"), {})
    robots["ArmHand"] = (arm_with_hand_urdf(folder), {"root_link": "palm"})
    return robots
