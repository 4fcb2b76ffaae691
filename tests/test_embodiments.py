"""The Embodiment API: joints, coupling, template, batched FK, joint masks."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from kite_envs import embodiments
from kite_envs.bench.fk import reference_fk
from kite_envs.embodiments import WRIST_JOINTS

EXPECTED_JOINTS = {  # actuated (= action dim), all model joints
    "Gripper": (7, 8),
    "ShadowHand": (26, 30),
    "WujiHand": (26, 26),
    "AllegroHand": (22, 22),
    "BarrettHand": (10, 14),
    "Composite": (7, 8),
    "JawFinger": (11, 12),
}


@pytest.fixture(scope="module", params=list(EXPECTED_JOINTS))
def robot(request):
    return embodiments.load(request.param)


def test_names_are_the_seven_builtins():
    assert embodiments.names() == ("Gripper", "ShadowHand", "WujiHand", "AllegroHand", "BarrettHand", "Composite",
                                   "JawFinger")


def test_unknown_name_lists_valid_ones():
    with pytest.raises(ValueError, match="unknown embodiment 'Octopus'.*Gripper, ShadowHand, WujiHand"):
        embodiments.load("Octopus")


@pytest.mark.parametrize("alias,name", [("shadow", "ShadowHand"), ("WUJI", "WujiHand"), ("allegro", "AllegroHand"),
                                        ("gripper", "Gripper"), ("compositE", "Composite"), ("barrett", "BarrettHand"),
                                        ("Robotiq+Stick", "Composite"), ("jawfinger", "JawFinger")])
def test_aliases(alias, name):
    assert embodiments.load(alias).name == name


def test_joint_counts_and_order(robot):
    actuated, total = EXPECTED_JOINTS[robot.name]
    assert robot.num_joints == actuated
    assert robot.model.njnt == total
    assert robot.joint_names[:6] == WRIST_JOINTS
    assert robot.joint_limits.shape == (actuated, 2)
    assert np.all(robot.joint_limits[:, 0] < robot.joint_limits[:, 1])
    # action order = actuator order: actuator i drives joint_names[i]
    for i, name in enumerate(robot.joint_names):
        assert robot.model.joint(robot.model.actuator_trnid[i, 0]).name == name


def test_reference_figures_carry_over():
    wuji = embodiments.load("WujiHand")
    model = wuji.model
    # Wuji thumb joint 1: range [0.0475, 1.6033] rad, force limit 0.4452 N*m, kp 0.4084
    j = wuji.joint_names.index("finger1_joint1")
    np.testing.assert_allclose(wuji.joint_limits[j], [0.0475, 1.6033])
    np.testing.assert_allclose(model.actuator_forcerange[j], [-0.4452, 0.4452])
    np.testing.assert_allclose(model.actuator_gainprm[j, 0], 0.40844710645048043)
    allegro = embodiments.load("AllegroHand")
    k = allegro.joint_names.index("joint_13.0")
    np.testing.assert_allclose(allegro.joint_limits[k], [-0.105, 1.163])
    gripper = embodiments.load("Gripper")
    assert gripper.joint_limits[-1, 1] * 2 == pytest.approx(0.085)  # 85 mm stroke


def test_spec_is_fresh_each_call(robot):
    a, b = robot.spec(), robot.spec()
    a.worldbody.add_body(name="extra_body_for_test")
    assert b.compile().nbody == robot.model.nbody
    assert a.compile().nbody == robot.model.nbody + 1


def test_template_size_and_units(robot):
    t = robot.template
    assert 100 <= len(t) <= 300
    np.testing.assert_allclose(np.linalg.norm(t.normals, axis=1), 1.0, atol=1e-9)
    assert set(t.body_names) <= set(robot.body_names)
    assert np.all(np.diff(t.body_ids) >= 0)
    assert np.abs(t.points).max() < 0.2  # metres, in link frames


def test_template_lies_on_its_geom_with_outward_normals(robot):
    """A ray from 5 mm out along each point's normal, cast back, meets the point's geom at 5 mm."""
    model, t = robot.model, robot.template
    offset = 0.005
    for p, n, g in zip(t.points, t.normals, t.geom_ids):
        rot = np.zeros(9)
        mujoco.mju_quat2Mat(rot, model.geom_quat[g])
        start = p + offset * n
        dist = mujoco.mju_rayGeom(model.geom_pos[g], rot, model.geom_size[g], start, -n, int(model.geom_type[g]))
        assert dist == pytest.approx(offset, abs=1e-6), (robot.name, model.geom(g).name)


def test_template_is_exposed_at_rest(robot):
    """With the fingers straight almost every point is reached first on its own geom from
    outside: no template points buried inside the robot."""
    model = robot.model
    data = mujoco.MjData(model)
    q = robot.clip(np.zeros((1, robot.num_joints)))
    data.qpos[:] = robot.full_qpos(q)[0]
    mujoco.mj_forward(model, data)
    points, normals = robot.fk(q)
    geomid = np.zeros(1, dtype=np.int32)
    hits = 0
    for p, n, g in zip(points[0], normals[0], robot.template.geom_ids):
        group = np.zeros(6, dtype=np.uint8)
        group[model.geom_group[g]] = 1  # collision geoms only (Shadow draws visual meshes over them)
        mujoco.mj_ray(model, data, p + 0.002 * n, -n, group, 1, -1, geomid)
        hits += int(geomid[0] == g)
    assert hits >= 0.9 * len(points[0])


def test_template_denser_on_distal_links(robot):
    model, t = robot.model, robot.template
    def density(mask):
        geoms = np.unique(t.geom_ids[mask])
        from kite_envs.template import _surface_area
        return mask.sum() / sum(_surface_area(model, g) for g in geoms)
    assert density(t.distal) > 2.0 * density(~t.distal)


def test_fk_matches_mj_kinematics(robot):
    q = robot.sample_q(np.random.default_rng(0), 1000)
    points, normals = robot.fk(q)
    ref_points, ref_normals = reference_fk(robot, q)
    assert points.shape == (1000, len(robot.template), 3)
    assert np.abs(points - ref_points).max() <= 1e-6
    assert np.abs(normals - ref_normals).max() <= 1e-6
    np.testing.assert_allclose(np.linalg.norm(normals, axis=-1), 1.0, atol=1e-9)


def test_fk_is_the_same_one_configuration_at_a_time_and_batched(robot):
    # small batches take MuJoCo's kinematics, large ones the vectorised tree: one answer
    from kite_envs.embodiments.base import SMALL_BATCH
    q = robot.sample_q(np.random.default_rng(3), SMALL_BATCH + 1)
    batched_points, batched_normals = robot.fk(q)
    for i in range(len(q)):
        points, normals = robot.fk(q[i:i + 1])
        np.testing.assert_allclose(points[0], batched_points[i], atol=1e-12)
        np.testing.assert_allclose(normals[0], batched_normals[i], atol=1e-12)


def test_fk_torch_matches_numpy_and_has_gradients(robot):
    import torch
    q = robot.sample_q(np.random.default_rng(1), 64)
    qt = torch.tensor(q, requires_grad=True)
    points, normals = robot.fk(qt)
    ref_points, ref_normals = robot.fk(q)
    np.testing.assert_allclose(points.detach().numpy(), ref_points, atol=1e-12)
    np.testing.assert_allclose(normals.detach().numpy(), ref_normals, atol=1e-12)
    points[:, :, 2].sum().backward()
    # wrist_z moves every point by 1 in z: d(sum z)/d(wrist_z) = T per config
    np.testing.assert_allclose(qt.grad[:, 2].numpy(), len(robot.template), rtol=1e-9)


def test_fk_wrist_frame_is_world():
    gripper = embodiments.load("Gripper")
    q = np.zeros((1, gripper.num_joints))
    q2 = q.copy()
    q2[0, :3] = [0.1, -0.2, 0.3]
    p0, n0 = gripper.fk(q)
    p1, n1 = gripper.fk(q2)
    np.testing.assert_allclose(p1 - p0, np.broadcast_to([0.1, -0.2, 0.3], p0.shape), atol=1e-12)
    np.testing.assert_allclose(n1, n0, atol=1e-12)
    assert p0[0, :, 2].max() <= 1e-9  # at zero wrist rotation the hand hangs below the wrist


def test_fk_rejects_wrong_shapes(robot):
    with pytest.raises(ValueError, match=rf"shape \(B, {robot.num_joints}\)"):
        robot.fk(np.zeros((4, robot.num_joints + 1)))
    with pytest.raises(ValueError, match="shape"):
        robot.fk(np.zeros(robot.num_joints))


def test_gripper_jaws_mirror():
    gripper = embodiments.load("Gripper")
    q = gripper.sample_q(np.random.default_rng(2), 10)
    full = gripper.full_qpos(q)
    left = gripper.model.joint("finger_joint").qposadr[0]
    right = gripper.model.joint("right_finger_joint").qposadr[0]
    np.testing.assert_allclose(full[:, left], q[:, -1])
    np.testing.assert_allclose(full[:, right], q[:, -1])
    # closing the jaw by d brings the pads 2d closer
    open_q, closed_q = np.zeros((1, 7)), np.zeros((1, 7))
    closed_q[0, -1] = 0.02
    pad = [i for i, b in enumerate(gripper.template.body_names) if b.endswith("jaw")]
    width = lambda p: np.ptp(p[0, pad, 0])  # noqa: E731
    assert width(gripper.fk(open_q)[0]) - width(gripper.fk(closed_q)[0]) == pytest.approx(0.04, abs=1e-9)


def test_shadow_distal_joints_follow_middle():
    shadow = embodiments.load("ShadowHand")
    q = shadow.sample_q(np.random.default_rng(4), 10)
    full = shadow.full_qpos(q)
    for finger in ("FF", "MF", "RF", "LF"):
        j0 = shadow.model.joint(f"{finger}J0").qposadr[0]
        j1 = shadow.joint_names.index(f"{finger}J1")
        np.testing.assert_allclose(full[:, j0], q[:, j1])
    assert "FFJ0" not in shadow.joint_names and "THJ0" in shadow.joint_names


def test_coupling_rule_matches_simulated_physics(robot):
    """Servoing to q in MuJoCo (equalities on) settles at full_qpos(q)."""
    model = robot.spec().compile()
    model.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_CONTACT  # fingers may touch at random poses
    data = mujoco.MjData(model)
    lo, hi = robot.joint_limits.T
    q = lo + (hi - lo) * np.random.default_rng(5).uniform(0.3, 0.7, robot.num_joints)
    data.qpos[:] = robot.full_qpos(q)
    data.ctrl[:] = q
    for _ in range(500):
        mujoco.mj_step(model, data)
    np.testing.assert_allclose(data.qpos, robot.full_qpos(q), atol=0.02)


def test_joint_mask_marks_ancestors_only():
    wuji = embodiments.load("WujiHand")
    t = wuji.template
    index_tip = np.flatnonzero(t.body_names == "finger2_link4")
    mask = wuji.joint_mask(index_tip)
    names = np.array(wuji.joint_names)
    assert set(names[mask]) == set(WRIST_JOINTS) | {f"finger2_joint{k}" for k in range(1, 5)}
    palm = np.flatnonzero(t.body_names == "palm_link")
    assert set(names[wuji.joint_mask(palm)]) == set(WRIST_JOINTS)
    assert not wuji.joint_mask([]).any()
    with pytest.raises(IndexError):
        wuji.joint_mask([len(t)])


def test_joint_mask_includes_coupled_drivers():
    gripper = embodiments.load("Gripper")
    right_pad = np.flatnonzero(gripper.template.body_names == "right_jaw")
    assert gripper.joint_mask(right_pad)[-1]  # the jaw actuator moves the mirrored jaw
    shadow = embodiments.load("ShadowHand")
    distal = np.flatnonzero(shadow.template.body_names == "ffdistal")
    mask = dict(zip(shadow.joint_names, shadow.joint_mask(distal)))
    assert mask["FFJ1"] and mask["FFJ2"] and mask["FFJ3"] and not mask["MFJ1"] and not mask["THJ0"]


def test_joint_mask_agrees_with_fk(robot):
    """Moving a joint outside the mask never moves the chosen points."""
    rng = np.random.default_rng(6)
    q = robot.sample_q(rng, 1)
    for body in np.unique(robot.template.body_ids)[:6]:
        idx = np.flatnonzero(robot.template.body_ids == body)
        mask = robot.joint_mask(idx)
        moved = q.copy()
        moved[0, ~mask] = robot.sample_q(rng, 1)[0, ~mask]
        np.testing.assert_allclose(robot.fk(moved)[0][0, idx], robot.fk(q)[0][0, idx], atol=1e-12)
