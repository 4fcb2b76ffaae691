"""Example robot files: a small three-finger hand of primitives, as a URDF.

Used by the tests, the benchmarks and the "bring your own robot" tutorial:

>>> from kite_envs.embodiments.examples import three_finger_urdf
>>> path = three_finger_urdf(Path("/tmp"))   # writes /tmp/three_finger_hand.urdf
>>> kite_envs.register_embodiment(path)      # -> embodiment "ThreeFingerHand"
"""

from __future__ import annotations

import math
from pathlib import Path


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


def three_finger_urdf(folder: Path, name: str = "three_finger_hand.urdf") -> Path:
    """Write a three-finger hand (palm cylinder, 3 fingers x 2 revolute joints, the
    distal joint of each finger mimicking its base joint) and return its path."""
    fingers = "".join(_finger(i, 2 * math.pi * i / 3) for i in range(3))
    text = f"""<?xml version="1.0"?>
<robot name="three_finger_hand">
  <link name="palm">
    <inertial><mass value="0.2"/><inertia ixx="1e-4" iyy="1e-4" izz="1e-4" ixy="0" ixz="0" iyz="0"/></inertial>
    <collision><origin xyz="0 0 0.01"/><geometry><cylinder radius="0.045" length="0.02"/></geometry></collision>
  </link>{fingers}
</robot>
"""
    path = folder / name
    path.write_text(text)
    return path
