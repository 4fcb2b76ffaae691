"""Point clouds: the culled, table-skipping ray cast sees exactly what brute force sees."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import kite_envs


@pytest.mark.parametrize("env_id", ["KITE/CubePick-ShadowHand-v0", "KITE/KeyboardPress-Gripper-v0",
                                    "KITE/BottlePump-WujiHand-v0"])
def test_fast_cast_equals_brute_force(env_id):
    env = gym.make(env_id)
    expert = kite_envs.make_expert(env)
    obs, _ = env.reset(seed=3)
    expert.reset()
    caster, data = env.unwrapped.caster, env.unwrapped.data
    checked = 0
    for _ in range(60):
        obs, _, terminated, truncated, _ = env.step(expert.act(obs))
        rays, geomid, dist = caster.cast(data)
        all_geomid, all_dist = caster.cast_all(data)
        fast = rays[caster._is_object[geomid]]
        brute = np.flatnonzero(caster._is_object[all_geomid])
        np.testing.assert_array_equal(np.sort(fast), brute)
        order = np.argsort(rays)
        hit = caster._is_object[geomid[order]]
        np.testing.assert_allclose(dist[order][hit], all_dist[brute], atol=1e-12)
        checked += len(brute)
        if terminated or truncated:
            break
    assert checked > 1000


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


def _hit_points(caster, data):
    rays, geomid, dist = caster.cast(data)
    hit = caster._is_object[geomid]
    points = caster._all_origins[rays[hit]] + caster._all_dirs[rays[hit]] * dist[hit][:, None]
    return points.astype(np.float32)


@pytest.mark.parametrize("num_points", [16, 4096])
def test_cloud_resampling_keeps_every_hit_or_draws_distinct_ones(num_points):
    """Fewer hits than N: every hit is in the cloud; more: N distinct hits, no repeats."""
    env = gym.make("KITE/BottlePump-Gripper-v0", num_points=num_points)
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
