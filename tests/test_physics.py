"""Physics that cannot be cheated: self-collision, stiff contacts, force limits, the new robots.

The full penetration table (every env, expert and a full-force push) is a benchmark:
``kite-bench penetration``.
"""

from __future__ import annotations

import math

import gymnasium as gym
import mujoco
import numpy as np
import pytest

from kite_envs import embodiments
from kite_envs.bench.penetration import measure
from kite_envs.embodiments import barrett_hand
from kite_envs.embodiments.parts import ROBOT_CONAFFINITY, ROBOT_CONTYPE


def test_robot_links_collide_with_each_other():
    assert ROBOT_CONTYPE & ROBOT_CONAFFINITY  # robot geom meets robot geom
    for name in embodiments.names():
        model = embodiments.load(name).model
        collide = [g for g in range(model.ngeom) if model.geom_contype[g] or model.geom_conaffinity[g]]
        assert all(model.geom_contype[g] == ROBOT_CONTYPE and model.geom_conaffinity[g] == ROBOT_CONAFFINITY
                   for g in collide), name
        assert model.npair == 0, name  # explicit pairs would duplicate contacts


def test_exclusions_are_only_pairs_that_overlap_at_rest():
    wuji = embodiments.load("WujiHand")
    assert wuji.self_collision_exclusions  # finger roots inside the palm's box
    assert all("palm" in pair[0] or "palm" in pair[1] for pair in wuji.self_collision_exclusions)
    assert embodiments.load("Gripper").self_collision_exclusions == ()


def _deepest_overlap(model: mujoco.MjModel, data: mujoco.MjData, first: str, second: str) -> float:
    """Deepest overlap (m) between robot bodies whose names start with ``first`` and ``second``."""
    fromto = np.zeros(6)
    a_geoms = [g for g in range(model.ngeom) if model.body(model.geom_bodyid[g]).name.startswith("robot/" + first)]
    b_geoms = [g for g in range(model.ngeom) if model.body(model.geom_bodyid[g]).name.startswith("robot/" + second)]
    return max(max(-mujoco.mj_geomDistance(model, data, a, b, 0.02, fromto) for a in a_geoms for b in b_geoms), 0.0)


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_fingers_cannot_pass_through_each_other(sign):
    """Ring and little finger of the Wuji hand, flexed and spread hard against each other
    (one of the two signs drives them together), stop at contact instead of overlapping."""
    env = gym.make("KITE/CubePick-WujiHand-v0", num_points=16, camera_resolution=8)
    env.reset(seed=0)
    u = env.unwrapped
    names = list(u.embodiment.joint_names)
    lo, hi = u.embodiment.joint_limits.T
    target = u.target.copy()
    ring, little = names.index("finger4_joint2"), names.index("finger5_joint2")
    target[ring], target[little] = (lo[ring], hi[little]) if sign > 0 else (hi[ring], lo[little])
    target[names.index("finger4_joint1")] = target[names.index("finger5_joint1")] = 1.0
    for _ in range(30):
        env.step(target)
    assert _deepest_overlap(u.model, u.data, "finger4", "finger5") < 0.001


@pytest.mark.parametrize("env_id", ["KITE/CubePick-WujiHand-v0", "KITE/BottlePump-AllegroHand-v0",
                                    "KITE/KeyboardPress-BarrettHand-v0"])
def test_expert_episodes_keep_links_apart_and_contacts_stiff(env_id):
    figures = measure(env_id, "expert", episodes=2)
    assert figures["self_mm"] <= 1.0
    assert figures["robot_object_mm"] <= 2.0 and figures["object_table_mm"] <= 2.0 and figures["limit_mm"] <= 2.0


@pytest.mark.parametrize("env_id, episodes", [("KITE/CubePick-Gripper-v0", 2), ("KITE/KeyboardPress-Composite-v0", 2),
                                              ("KITE/BottlePump-WujiHand-v0", 5)])
def test_full_force_push_sinks_nothing_more_than_2_mm(env_id, episodes):
    """The wrist pushing down with its full 100 N. On the pump head, episode 5 (seed
    10000004) took the 14 g head 2.8 mm past its stop before the pump had its moving mass."""
    figures = measure(env_id, "descend", episodes=episodes)
    assert figures["robot_object_mm"] <= 2.0 and figures["object_table_mm"] <= 2.0 and figures["limit_mm"] <= 2.0


def test_force_limits_follow_the_published_figures():
    allegro = embodiments.load("AllegroHand").model
    hand = [a for a in range(allegro.nu) if not allegro.actuator(a).name.startswith("act_wrist")]
    np.testing.assert_allclose(allegro.actuator_forcerange[hand, 1], 0.7)
    wrist = embodiments.load("Gripper").model
    np.testing.assert_allclose(wrist.actuator_forcerange[:3, 1], 100.0)
    np.testing.assert_allclose(wrist.actuator_forcerange[3:6, 1], 12.0)


def test_barrett_hand_couplings_follow_the_drivetrain():
    hand = embodiments.load("BarrettHand")
    assert hand.joint_names[6:] == ("spread", "f1_prox", "f2_prox", "f3_prox")
    q = hand.clip(np.zeros(hand.num_joints))
    q[6:] = [1.2, 0.9, 0.6, 1.5]
    full = hand.full_qpos(q)
    model = hand.model

    def qpos(joint: str) -> float:
        return float(full[model.jnt_qposadr[model.joint(joint).id]])

    assert qpos("f1_spread") == pytest.approx(1.2)  # F1 mirrors F2's spread on one motor
    for finger, prox in (("f1", 0.9), ("f2", 0.6), ("f3", 1.5)):
        assert qpos(f"{finger}_dist") == pytest.approx(prox / 3)  # 125:1 and 93.75:1 -> 1/3
    np.testing.assert_allclose(hand.joint_limits[6:, 1], [math.pi, *[math.radians(140)] * 3])
    assert barrett_hand.A1 + barrett_hand.A2 + barrett_hand.A3 == pytest.approx(0.17)


def test_composite_is_a_gripper_with_a_stick():
    composite, gripper = embodiments.load("Composite"), embodiments.load("Gripper")
    assert composite.joint_names == gripper.joint_names  # the stick has no joint
    distal = {composite.model.body(int(b)).name for b in np.unique(composite.template.body_ids[composite.template.distal])}
    assert distal == {"left_jaw", "right_jaw", "stick"}
    q = composite.clip(np.zeros(composite.num_joints))
    points = composite.fk(q[None])[0][0]
    stick = composite.template.body_ids == composite.model.body("stick").id
    assert points[stick, 2].min() < points[~stick, 2].min() - 0.01  # its tip is the lowest point, fingers down
