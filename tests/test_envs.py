"""The environment contract: registration, spaces, actions, observations, contacts, determinism."""

from __future__ import annotations

import warnings

import gymnasium as gym
import mujoco
import numpy as np
import pytest

import kite_envs
from kite_envs.wrappers import NormalizedAction

TASKS = ("CubePick", "KeyboardPress", "BottlePump")
ROBOTS = ("Gripper", "ShadowHand", "WujiHand", "AllegroHand", "BarrettHand", "Composite", "JawFinger")
# every pair but the one a task refuses: the plain parallel jaw cannot hold a bottle and press its pump
ALL_IDS = [f"KITE/{t}-{e}-v0" for t in TASKS for e in ROBOTS if (t, e) != ("BottlePump", "Gripper")]


def make(env_id: str, **kwargs) -> gym.Env:
    return gym.make(env_id, **kwargs)


def test_twenty_builtin_ids_registered_and_the_refused_one_says_why():
    assert set(ALL_IDS) <= set(kite_envs.env_ids())
    assert len([i for i in kite_envs.env_ids() if i.split("-")[1] in ROBOTS]) == 20
    with pytest.raises(gym.error.NameNotFound, match="BottlePump-Gripper-v0 is not registered: BottlePump needs a "
                                                      "robot with at least 3 separately moving parts.*Gripper has 2"):
        gym.make("KITE/BottlePump-Gripper-v0")


def test_unknown_id_lists_valid_ones():
    with pytest.raises(gym.error.NameNotFound, match=r"Valid KITE ids: .*KITE/BottlePump-AllegroHand-v0.*"
                                                       r"KITE/KeyboardPress-WujiHand-v0"):
        gym.make("KITE/CubePik-Gripper-v0")


def test_bad_kwargs_are_named():
    with pytest.raises(ValueError, match="reward_type must be 'sparse' or 'dense'"):
        make("KITE/CubePick-Gripper-v0", reward_type="shaped")
    with pytest.raises(ValueError, match="camera count must be 1 to 4"):
        make("KITE/CubePick-Gripper-v0", num_cameras=7)
    with pytest.raises(ValueError, match="num_points must be positive"):
        make("KITE/CubePick-Gripper-v0", num_points=0)
    with pytest.raises(TypeError, match="unexpected keyword argument 'num_pionts'"):
        make("KITE/CubePick-Gripper-v0", num_pionts=64)


@pytest.mark.parametrize("env_id", ALL_IDS)
def test_gymnasium_and_sb3_env_checkers(env_id):
    from gymnasium.utils.env_checker import check_env
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    env = make(env_id, num_points=64, camera_resolution=16)
    check_env(env.unwrapped, skip_render_check=True)
    sb3_check_env(env.unwrapped, warn=False)
    env.close()


@pytest.mark.parametrize("env_id", ["KITE/CubePick-Gripper-v0", "KITE/KeyboardPress-WujiHand-v0",
                                    "KITE/BottlePump-ShadowHand-v0"])
def test_spaces_and_observation(env_id):
    env = make(env_id)
    obs, info = env.reset(seed=3)
    robot = env.unwrapped.embodiment
    assert env.action_space.shape == (robot.num_joints,)
    np.testing.assert_allclose(env.action_space.low, robot.joint_limits[:, 0].astype(np.float32))
    assert obs["point_cloud"].shape == (512, 3) and obs["point_cloud"].dtype == np.float32
    assert obs["point_features"].shape == (512, 1 + len(env.unwrapped.task.feature_names))
    assert obs["qpos"].shape == (robot.num_joints,)
    assert env.observation_space.contains(obs)
    assert obs["point_features"][:, 0].all()  # the object is visible at reset
    if env.unwrapped.task.feature_names:  # target key / pump head flagged, and only part of the cloud
        assert 0 < obs["point_features"][:, 1].sum() < 512
    for key in ("contact_points", "contact_normals", "contact_links", "is_success"):
        assert key in info


def test_point_cloud_is_the_object_only():
    env = make("KITE/CubePick-Gripper-v0")
    obs, info = env.reset(seed=5)
    local = obs["point_cloud"] - info["object_pos"]
    quat = info["object_quat"]
    rot = np.zeros(9)
    mujoco.mju_quat2Mat(rot, quat)
    local = local @ rot.reshape(3, 3)  # into the cube frame
    assert np.all(np.abs(local) <= 0.025 + 1e-4)  # on or in the 5 cm cube: no table, no robot
    assert np.isclose(np.abs(local).max(axis=1), 0.025, atol=1e-4).all()  # on its surface


def test_point_cloud_options():
    env = make("KITE/CubePick-Gripper-v0", num_points=100, num_cameras=1, depth_noise=0.002)
    obs, _ = env.reset(seed=0)
    assert obs["point_cloud"].shape == (100, 3)
    clean = make("KITE/CubePick-Gripper-v0", num_points=100, num_cameras=1)
    clean_obs, _ = clean.reset(seed=0)
    assert not np.array_equal(obs["point_cloud"], clean_obs["point_cloud"])  # noise applied
    assert np.abs(obs["point_cloud"] - clean_obs["point_cloud"]).max() < 0.02


def test_seed_randomises_the_scene_only_through_reset():
    env = make("KITE/CubePick-Gripper-v0")
    poses = [env.reset(seed=s)[1]["object_pos"] for s in (0, 1, 2)]
    again = env.reset(seed=1)[1]["object_pos"]
    np.testing.assert_array_equal(poses[1], again)
    assert not np.allclose(poses[0], poses[1])
    assert np.all(np.abs(np.array(poses)[:, :2]) <= 0.12 + 1e-3)  # within the documented +-12 cm
    # the scene does not depend on observation options
    other = make("KITE/CubePick-Gripper-v0", num_points=32, depth_noise=0.01)
    np.testing.assert_array_equal(other.reset(seed=1)[1]["object_pos"], again)


@pytest.mark.parametrize("bad,message", [
    (np.zeros(6), r"action has shape \(6,\); expected \(7,\)"),
    (np.zeros((1, 7)), r"expected \(7,\)"),
    (np.full(7, np.nan), r"NaN or inf for joints \['wrist_x'"),
    (np.r_[np.zeros(6), np.inf], r"NaN or inf for joints \['finger_joint'\]"),
    (np.r_[np.inf, -np.inf, np.zeros(5)], r"NaN or inf for joints \['wrist_x', 'wrist_y'\]"),
    ("open", "action must be an array of 7 floats"),
])
def test_invalid_actions_rejected_and_state_untouched(bad, message):
    env = make("KITE/CubePick-Gripper-v0")
    env.reset(seed=0)
    data = env.unwrapped.data
    before = (data.qpos.copy(), data.qvel.copy(), data.time)
    with pytest.raises(ValueError, match=message), warnings.catch_warnings():
        warnings.simplefilter("error")  # the error alone, no NumPy RuntimeWarning on the way
        env.step(bad)
    np.testing.assert_array_equal(data.qpos, before[0])
    np.testing.assert_array_equal(data.qvel, before[1])
    assert data.time == before[2]


def test_out_of_range_actions_are_clipped_and_rate_limited():
    env = make("KITE/CubePick-Gripper-v0")
    env.reset(seed=0)
    u = env.unwrapped
    start = u.target
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # finite, however large: clipped without an overflow warning
        env.step(np.full(7, np.finfo(np.float64).max))
    np.testing.assert_allclose(u.target - start, np.minimum(u.max_delta, env.action_space.high - start), atol=1e-6)
    env.reset(seed=0)
    env.step(np.full(7, 1e6, dtype=np.float32))
    moved = u.target - start
    np.testing.assert_allclose(moved, np.minimum(u.max_delta, env.action_space.high - start), atol=1e-6)
    for _ in range(100):
        env.step(np.full(7, 1e6, dtype=np.float32))
    np.testing.assert_allclose(u.target, env.action_space.high, atol=1e-6)


def test_holding_home_keeps_the_robot_still():
    env = make("KITE/BottlePump-WujiHand-v0")
    obs, _ = env.reset(seed=0)
    home = env.unwrapped.home
    for _ in range(20):
        obs, *_ = env.step(home)
    np.testing.assert_allclose(obs["qpos"][:6], home[:6], atol=2e-3)


def test_contacts_lie_on_the_object_with_outward_normals():
    env = make("KITE/CubePick-Gripper-v0")
    expert = kite_envs.make_expert(env)
    obs, info = env.reset(seed=2)
    expert.reset()
    seen = 0
    for _ in range(60):
        obs, _, terminated, truncated, info = env.step(expert.act(obs))
        points, normals = info["contact_points"], info["contact_normals"]
        if len(points):
            seen += len(points)
            rot = np.zeros(9)
            mujoco.mju_quat2Mat(rot, info["object_quat"])
            local = (points - info["object_pos"]) @ rot.reshape(3, 3)
            np.testing.assert_allclose(np.abs(local).max(axis=1), 0.025, atol=1.5e-3)  # on the cube surface
            np.testing.assert_allclose(np.linalg.norm(normals, axis=1), 1.0, atol=1e-6)
            assert np.all(np.sum(normals * (points - info["object_pos"]), axis=1) > 0)  # out of the cube
            assert set(info["contact_links"]) <= {"left_jaw", "right_jaw", "gripper_base"}
        if terminated or truncated:
            break
    assert seen > 0


def _episode(env_id: str, seed: int) -> list:
    env = make(env_id)
    expert = kite_envs.make_expert(env)
    obs, info = env.reset(seed=seed)
    expert.reset()
    trace = [(obs, 0.0, info)]
    done = False
    while not done:
        obs, reward, terminated, truncated, info = env.step(expert.act(obs))
        trace.append((obs, reward, info))
        done = terminated or truncated
    return trace


@pytest.mark.parametrize("env_id", ["KITE/CubePick-AllegroHand-v0", "KITE/KeyboardPress-Gripper-v0"])
def test_same_seed_same_episode(env_id):
    a, b = _episode(env_id, 11), _episode(env_id, 11)
    assert len(a) == len(b)
    for (oa, ra, ia), (ob, rb, ib) in zip(a, b):
        for key in oa:
            np.testing.assert_array_equal(oa[key], ob[key])
        assert ra == rb
        np.testing.assert_array_equal(ia["contact_points"], ib["contact_points"])
        np.testing.assert_array_equal(ia["contact_normals"], ib["contact_normals"])
        assert ia["contact_links"] == ib["contact_links"]
    c = _episode(env_id, 12)
    assert not np.array_equal(a[0][0]["point_cloud"], c[0][0]["point_cloud"])


def test_rewards_sparse_and_dense():
    sparse = _episode("KITE/BottlePump-Composite-v0", 4)
    rewards = [r for _, r, _ in sparse[1:]]
    assert set(rewards) <= {0.0, 1.0} and rewards[-1] == 1.0 and sparse[-1][2]["is_success"]
    env = make("KITE/BottlePump-Composite-v0", reward_type="dense")
    expert = kite_envs.make_expert(env)
    obs, _ = env.reset(seed=4)
    expert.reset()
    dense = []
    for _ in range(200):
        obs, reward, terminated, truncated, info = env.step(expert.act(obs))
        dense.append(reward)
        if terminated or truncated:
            break
    assert all(0.0 <= r <= 1.0 for r in dense)
    assert dense[-1] > dense[0] + 0.5  # holding and pumping raise the shaped reward


def test_success_can_be_kept_running():
    env = make("KITE/KeyboardPress-Gripper-v0", terminate_on_success=False)
    expert = kite_envs.make_expert(env)
    obs, _ = env.reset(seed=1)
    expert.reset()
    successes, terminated = 0, False
    for _ in range(100):
        obs, _, terminated, truncated, info = env.step(expert.act(obs))
        successes += info["is_success"]
        assert not terminated
        if truncated:
            break
    assert successes > 1


def test_time_limit_truncates():
    env = make("KITE/KeyboardPress-Gripper-v0")
    env.reset(seed=0)
    home = env.unwrapped.home
    for t in range(1, 200):
        _, _, terminated, truncated, _ = env.step(home)
        if truncated:
            break
    assert t == env.unwrapped.task.horizon and not terminated


def test_instability_is_rolled_back_and_reported():
    env = make("KITE/CubePick-Gripper-v0")
    obs, _ = env.reset(seed=0)
    env.step(env.unwrapped.home)
    good_qpos = env.unwrapped.data.qpos.copy()
    env.unwrapped.data.qvel[:] = np.nan  # simulate a blown-up state
    obs, reward, terminated, truncated, info = env.step(env.unwrapped.home)
    assert truncated and "unstable" in info
    assert all(np.isfinite(v).all() for v in obs.values())
    np.testing.assert_allclose(env.unwrapped.data.qpos, good_qpos)


def test_cube_off_table_is_a_failure():
    env = make("KITE/CubePick-Gripper-v0")
    env.reset(seed=0)
    u = env.unwrapped
    adr = u.model.jnt_qposadr[u.model.joint("obj/cube_joint").id]
    u.data.qpos[adr:adr + 3] = [0.5, 0.0, 0.2]  # test fixture: place the cube beyond the table edge
    _, _, terminated, truncated, info = env.step(u.home)
    assert terminated and info["failure"] == "cube fell off the table"


def test_normalized_action_wrapper():
    env = NormalizedAction(make("KITE/CubePick-Gripper-v0"))
    assert env.action_space.low.min() == -1.0 and env.action_space.high.max() == 1.0
    inner = env.unwrapped.action_space
    np.testing.assert_allclose(env.action(np.ones(7)), inner.high)
    np.testing.assert_allclose(env.action(-np.ones(7)), inner.low)
    np.testing.assert_allclose(env.reverse_action(env.action(np.full(7, 0.3))), 0.3, atol=1e-6)
    with pytest.raises(ValueError, match=r"expected \(7,\)"):
        env.step(np.zeros(3))


def test_rgb_rendering():
    env = make("KITE/CubePick-WujiHand-v0", render_mode="rgb_array", render_width=160, render_height=120)
    env.reset(seed=0)
    frame = env.render()
    assert frame.shape == (120, 160, 3) and frame.dtype == np.uint8
    assert frame.std() > 10  # a real picture, not a blank buffer
    env.close()


def test_async_vector_env_runs_with_fixed_size_contacts():
    make_fn = lambda: gym.make("KITE/KeyboardPress-Gripper-v0", num_points=32, max_contacts=8)  # noqa: E731
    envs = gym.vector.AsyncVectorEnv([make_fn] * 2)
    obs, _ = envs.reset(seed=[3, 4])
    single = make_fn()
    single_obs, _ = single.reset(seed=4)
    np.testing.assert_array_equal(obs["point_cloud"][1], single_obs["point_cloud"])  # seeds reach the workers
    actions = np.stack([envs.single_action_space.low] * 2)
    obs, rewards, terminated, truncated, info = envs.step(actions)
    assert info["contact_points"].shape == (2, 8, 3) and obs["qpos"].shape == (2, 7)
    envs.close()


def test_variable_contact_arrays_need_max_contacts_for_vector_envs():
    env = make("KITE/CubePick-Gripper-v0", max_contacts=4)
    _, info = env.reset(seed=0)
    assert info["contact_points"].shape == (4, 3) and info["contact_count"] == 0
    assert info["contact_links"] == ("",) * 4
    with pytest.raises(ValueError, match="max_contacts must be None or a positive int"):
        make("KITE/CubePick-Gripper-v0", max_contacts=0)


def test_human_rendering_without_a_display_says_what_to_do(monkeypatch):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    env = make("KITE/CubePick-Gripper-v0", render_mode="human")  # constructing needs no window (check_env does this)
    env.reset(seed=0)
    with pytest.warns(RuntimeWarning, match="needs a display.*render_mode='rgb_array'"):
        assert env.render() is None
