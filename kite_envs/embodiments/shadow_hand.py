"""ShadowHand: the Shadow Dexterous Hand model shipped in ``gymnasium-robotics``.

The model files (``envs/assets/hand/*.xml`` and their STL meshes) are read from the
installed package; only the hand from the wrist joint down is kept (the forearm is
replaced by the floating wrist). 24 joints, 20 actuators, as in the file. Changes,
all for a clean, exactly known kinematic model:

- The four distal-joint coupling tendons (``T_*J1c``, a tendon-length limit of +-1 mm
  holding J0 near J1) become joint equalities ``J0 = J1``, the 1:1 coupling of the real
  hand's shared tendon; ``full_qpos`` fills J0 in by the same rule. The remaining
  tendons only restate joint limits and are dropped.
- Names lose their ``robot0:`` prefix; touch sites and sensors are dropped.

Collision: the file's own primitive shapes (capsules, boxes); the meshes are visual only.
Hand frame (the file's wrist body): fingers along +z, palm facing -y.
"""

from __future__ import annotations

from pathlib import Path

import mujoco

from kite_envs.embodiments.base import Embodiment
from kite_envs.embodiments.wrist import attach_hand, finish_robot_spec, new_robot_spec

_PREFIX = "robot0:"
COUPLED = {"FFJ0": "FFJ1", "MFJ0": "MFJ1", "RFJ0": "RFJ1", "LFJ0": "LFJ1"}  # follower: leader


def asset_dir() -> Path:
    """``gymnasium_robotics/envs/assets`` of the installed package (found without importing it)."""
    import importlib.util

    spec = importlib.util.find_spec("gymnasium_robotics")
    if spec is None or spec.origin is None:
        raise ImportError("the ShadowHand model files come from the 'gymnasium-robotics' package: "
                          "pip install gymnasium-robotics")
    path = Path(spec.origin).parent / "envs" / "assets"
    if not (path / "hand" / "robot.xml").is_file():
        raise FileNotFoundError(f"Shadow hand model not found under {path}/hand; reinstall gymnasium-robotics")
    return path


def _load_shadow_spec() -> mujoco.MjSpec:
    assets = asset_dir()
    xml = f"""<mujoco>
      <compiler angle="radian" meshdir="{assets / 'stls' / 'hand'}" texturedir="{assets / 'textures'}"/>
      <include file="{assets / 'hand' / 'shared.xml'}"/>
      <asset><include file="{assets / 'hand' / 'shared_asset.xml'}"/></asset>
      <worldbody><include file="{assets / 'hand' / 'robot.xml'}"/></worldbody>
    </mujoco>"""
    spec = mujoco.MjSpec.from_string(xml)
    for sensor in list(spec.sensors):
        spec.delete(sensor)
    for tendon in list(spec.tendons):
        spec.delete(tendon)
    for site in list(spec.sites):
        spec.delete(site)
    for texture in list(spec.textures):
        if texture.type == mujoco.mjtTexture.mjTEXTURE_SKYBOX:  # scenes bring their own backdrop
            spec.delete(texture)
    for element in spec.bodies + spec.joints + spec.geoms + spec.actuators:
        element.name = element.name.removeprefix(_PREFIX)
    for actuator in spec.actuators:
        actuator.target = actuator.target.removeprefix(_PREFIX)
    for pair in spec.pairs:
        pair.geomname1 = pair.geomname1.removeprefix(_PREFIX)
        pair.geomname2 = pair.geomname2.removeprefix(_PREFIX)
    # The file's size and user-data fields would clash with the parent spec on attach.
    for field in ("njmax", "nconmax", "nuser_jnt", "nuser_site", "nuser_tendon", "nuser_actuator",
                  "nuser_sensor"):
        setattr(spec, field, -1)
    for element in spec.joints + spec.actuators:
        element.userdata = []
    for follower, leader in COUPLED.items():
        spec.add_equality(type=mujoco.mjtEq.mjEQ_JOINT, name=f"couple_{follower}", name1=follower, name2=leader,
                          data=[0, 1, 0, 0, 0] + [0] * 7)
    return spec


def build_spec() -> mujoco.MjSpec:
    """Fresh spec of the Shadow hand on the floating wrist."""
    spec, wrist = new_robot_spec("kite_shadow_hand")
    shadow = _load_shadow_spec()
    attach_hand(spec, wrist, shadow.body("wrist"))
    return finish_robot_spec(spec)


def make() -> Embodiment:
    return Embodiment("ShadowHand", build_spec, description="Shadow hand (gymnasium-robotics model), 24 joints")

