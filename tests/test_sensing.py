"""Point clouds: the culled, table-skipping ray cast sees exactly what brute force sees."""

from __future__ import annotations

import math
import struct

import gymnasium as gym
import numpy as np
import pytest

import kite_envs


def _assert_fast_cast_equals_brute_force(caster, data) -> int:
    """The sensor's culled cast against its ray scene finds exactly the object hits, at
    exactly the distances, of every pixel's ray cast against the whole scene."""
    rays, geomid, dist = caster.cast(data)
    all_geomid, all_dist = caster.cast_all(data)
    fast = rays[caster._is_object[geomid]]
    brute = np.flatnonzero(caster._is_object[all_geomid])
    np.testing.assert_array_equal(np.sort(fast), brute)
    order = np.argsort(rays)
    hit = caster._is_object[geomid[order]]
    np.testing.assert_array_equal(geomid[order][hit], all_geomid[brute])
    np.testing.assert_array_equal(dist[order][hit], all_dist[brute])
    return len(brute)


@pytest.mark.parametrize("env_id", ["KITE/CubePick-ShadowHand-v0", "KITE/KeyboardPress-Gripper-v0",
                                    "KITE/BottlePump-WujiHand-v0", "KITE/KeyboardPress-AllegroHand-v0",
                                    "KITE/BottlePump-Composite-v0"])
def test_fast_cast_equals_brute_force(env_id):
    env = gym.make(env_id)
    expert = kite_envs.make_expert(env)
    obs, _ = env.reset(seed=3)
    expert.reset()
    caster, data = env.unwrapped.caster, env.unwrapped.data
    assert caster.rays.model is not env.unwrapped.model  # built-ins have no mesh colliders: the small ray scene
    checked = 0
    for _ in range(60):
        obs, _, terminated, truncated, _ = env.step(expert.act(obs))
        checked += _assert_fast_cast_equals_brute_force(caster, data)
        if terminated or truncated:
            break
    assert checked > 1000


def _write_box_stl(path, half_sizes) -> None:
    """A binary STL box centred on the origin (m)."""
    corners = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)]) * half_sizes
    faces = [(0, 1, 3), (0, 3, 2), (4, 6, 7), (4, 7, 5), (0, 4, 5), (0, 5, 1),
             (2, 3, 7), (2, 7, 6), (0, 2, 6), (0, 6, 4), (1, 5, 7), (1, 7, 3)]
    body = b"".join(struct.pack("<12fH", 0, 0, 0, *corners[list(f)].ravel(), 0) for f in faces)
    path.write_bytes(bytes(80) + struct.pack("<I", len(faces)) + body)


def test_mesh_collider_robot_is_cast_against_the_scene(tmp_path):
    """A robot with a mesh collision shape gets no copied ray scene (MuJoCo would re-centre
    the mesh), yet its palm still hides the cube and the hits are still brute force's."""
    _write_box_stl(tmp_path / "palm.stl", (0.04, 0.04, 0.01))
    inertial = ('<inertial><mass value="0.1"/>'
                '<inertia ixx="1e-5" iyy="1e-5" izz="1e-5" ixy="0" ixz="0" iyz="0"/></inertial>')
    (tmp_path / "mesh_palm.urdf").write_text(f"""<robot name="mesh_palm">
      <link name="palm">{inertial}<collision><geometry><mesh filename="palm.stl"/></geometry></collision></link>
      <link name="finger">{inertial}<collision><origin xyz="0 0 -0.03"/><geometry><box size="0.015 0.015 0.05"/>
        </geometry></collision></link>
      <joint name="bend" type="revolute"><parent link="palm"/><child link="finger"/><origin xyz="0.03 0 -0.01"/>
        <axis xyz="0 1 0"/><limit lower="0" upper="1.2" effort="1" velocity="1"/></joint></robot>""")
    # the finger hangs along the palm's -z; keep the palm facing down (the mount detection would turn it over)
    kite_envs.register_embodiment(tmp_path / "mesh_palm.urdf", name="MeshPalmHand", mount_rpy=(math.pi, 0, 0))
    env = gym.make("KITE/CubePick-MeshPalmHand-v0")
    env.reset(seed=0)
    u = env.unwrapped
    assert u.caster.rays.model is u.model
    visible = _assert_fast_cast_equals_brute_force(u.caster, u.data)
    target = u.home.copy()
    cube = u.data.xpos[u.model.body("obj/cube").id]
    target[:3] = [cube[0], cube[1], 0.07]  # the palm 1 cm above the cube's top face
    target[-1] = 1.2  # the finger folded away from the cube
    for _ in range(30):
        env.step(target)
    covered = _assert_fast_cast_equals_brute_force(u.caster, u.data)
    assert covered < 0.8 * visible


def test_robot_occludes_the_object():
    """Lowering the gripper over the cube hides part of it from the cameras."""
    env = gym.make("KITE/CubePick-Gripper-v0", num_points=64)
    env.reset(seed=0)
    u = env.unwrapped
    visible = u.caster.point_cloud(u.data, np.random.default_rng(0)).hits
    target = u.home.copy()
    cube = u.data.xpos[u.model.body("obj/cube").id]
    target[:3] = [cube[0], cube[1], 0.16]  # jaws just above the cube
    for _ in range(30):
        env.step(target)
    covered = u.caster.point_cloud(u.data, np.random.default_rng(0)).hits
    assert covered < 0.8 * visible


def test_cloud_without_the_robot_shows_what_it_covers_and_changes_nothing():
    """The occlusion diagnostic sees the hidden part of the cube, agrees with the observed
    cloud when the robot covers nothing, and leaves the episode as it would have run."""
    def lowered(probe: bool):
        env = gym.make("KITE/CubePick-Gripper-v0", num_points=64)
        obs, _ = env.reset(seed=0)
        u = env.unwrapped
        clear_at_reset = u.point_cloud_without_robot(np.random.default_rng(0)).hits
        target = u.home.copy()
        cube = u.data.xpos[u.model.body("obj/cube").id]
        target[:3] = [cube[0], cube[1], 0.18]  # jaws over the cube, not touching it (it stays put)
        clear = None
        for _ in range(30):
            if probe:
                clear = u.point_cloud_without_robot(np.random.default_rng(1))
            obs, *_ = env.step(target)
        return u, obs, clear_at_reset, clear

    u, obs, clear_at_reset, clear = lowered(probe=True)
    _, obs_plain, _, _ = lowered(probe=False)
    np.testing.assert_array_equal(obs["point_cloud"], obs_plain["point_cloud"])
    np.testing.assert_array_equal(obs["qpos"], obs_plain["qpos"])
    clear = u.point_cloud_without_robot(np.random.default_rng(1))
    assert u.cloud_hits < clear.hits  # the jaws cover part of the cube ...
    assert clear.hits == clear_at_reset  # ... which, without them, is seen as at the start
    assert np.isfinite(clear.points).all() and clear.points[:, 2].max() < 0.06  # the cube only, not the jaws


def _hit_points(caster, data):
    rays, geomid, dist = caster.cast(data)
    hit = caster._is_object[geomid]
    points = caster._all_origins[rays[hit]] + caster._all_dirs[rays[hit]] * dist[hit][:, None]
    return points.astype(np.float32)


@pytest.mark.parametrize("num_points", [16, 4096])
def test_cloud_resampling_keeps_every_hit_or_draws_distinct_ones(num_points):
    """Fewer hits than N: every hit is in the cloud; more: N distinct hits, no repeats."""
    env = gym.make("KITE/BottlePump-Composite-v0", num_points=num_points)
    obs, _ = env.reset(seed=5)
    u = env.unwrapped
    hits = _hit_points(u.caster, u.data)
    cloud = obs["point_cloud"]
    assert cloud.shape == (num_points, 3)
    unique = np.unique(cloud, axis=0)
    if num_points < len(hits):
        assert len(unique) == num_points
    else:
        assert len(unique) == len(hits)
    assert {tuple(p) for p in unique} <= {tuple(p) for p in hits}
