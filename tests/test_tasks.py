"""The tasks' rules: wide placement, key sequences, hold-and-pump strokes, refusals, blind floors.

The full floors table (5 policies x every registered env x 100 episodes) is a benchmark:
``kite-bench floors``; here a few episodes per cell show that blind policies do not succeed.
"""

from __future__ import annotations

import gymnasium as gym
import mujoco
import numpy as np
import pytest

import kite_envs
from kite_envs.bench.floors import BLIND, POLICIES, evaluate
from kite_envs.embodiments.analysis import moving_sides
from kite_envs.env import KiteEnv
from kite_envs.tasks import make_task
from kite_envs.tasks.bottle_pump import TRAVEL as PUMP_TRAVEL
from kite_envs.tasks.keyboard_press import COLS, PITCH, ROWS, TRAVEL, key_offsets

SMALL = {"num_points": 64, "camera_resolution": 16}


@pytest.mark.parametrize("env_id", ["KITE/CubePick-WujiHand-v0", "KITE/KeyboardPress-BarrettHand-v0",
                                    "KITE/BottlePump-Composite-v0", "KITE/BottlePump-AllegroHand-v0"])
def test_blind_policies_fail(env_id):
    for policy in POLICIES:
        result = evaluate(env_id, policy, episodes=3)
        assert result["successes"] == 0, (env_id, policy)
    assert set(BLIND) < set(POLICIES)


def test_objects_are_placed_over_a_wide_area_with_random_yaw():
    env = gym.make("KITE/KeyboardPress-WujiHand-v0", **SMALL)
    poses = []
    for seed in range(12):
        _, info = env.reset(seed=seed)
        quat = info["keyboard_quat"]
        poses.append((*info["keyboard_pos"][:2], 2 * np.arctan2(quat[3], quat[0])))
    poses = np.array(poses)
    assert np.ptp(poses[:, 0]) > 0.08 and np.ptp(poses[:, 1]) > 0.08  # spread over +-8 cm
    assert np.abs(poses[:, :2]).max() <= 0.08 + 1e-6
    yaw = (poses[:, 2] + np.pi) % (2 * np.pi) - np.pi
    assert np.ptp(yaw) > np.pi  # every heading, not a narrow band


def test_the_expert_turns_the_hand_to_the_rows_at_most_a_quarter_turn():
    # A keyboard turned by half a turn looks the same to within its row stagger, so the
    # press goals follow the rows' direction, not the full yaw: demonstrations a learner
    # can reproduce from what it sees.
    env = gym.make("KITE/KeyboardPress-WujiHand-v0", **SMALL)
    base = env.unwrapped
    folded = 0
    for seed in range(12):
        _, info = env.reset(seed=seed)
        quat = info["keyboard_quat"]
        yaw = 2 * np.arctan2(quat[3], quat[0])
        for goal in base.task.expert_goals(base.model, base.data):
            assert -np.pi / 2 <= goal.yaw < np.pi / 2
            turn = (goal.yaw - yaw + np.pi) % (2 * np.pi) - np.pi  # 0 or a half turn
            assert min(abs(turn), np.pi - abs(turn)) < 1e-9
        folded += abs(turn) > 1.0
    assert 0 < folded < 12  # both halves of the yaw range occur


def test_keyboard_is_sized_like_a_real_one():
    offsets = key_offsets()
    assert len(offsets) == ROWS * COLS == 30
    row = offsets[:COLS]
    np.testing.assert_allclose(np.diff(row[:, 0]), PITCH)
    assert PITCH == pytest.approx(0.01905)
    assert TRAVEL == pytest.approx(0.004)


class Keyboard:
    """Presses keys of a KeyboardPress env directly (a test harness, not a policy): each key
    joint is driven by writing qpos, so the task's rules can be checked step by step."""

    def __init__(self, num_keys: int = 3) -> None:
        self.env = gym.make("KITE/KeyboardPress-Gripper-v0", task_options={"num_keys": num_keys}, **SMALL)
        _, self.info = self.env.reset(seed=3)
        self.u = self.env.unwrapped
        self.task = self.u.task

    def set_keys(self, depths: dict[int, float]) -> dict:
        data = self.u.data
        data.qpos[self.task._key_qadr] = 0.0
        for key, fraction in depths.items():
            data.qpos[self.task._key_qadr[key]] = -fraction * TRAVEL
        mujoco.mj_forward(self.u.model, data)
        status = self.task.evaluate(self.u.model, data, self.u.contacts.extract(data), self.u._robot_bodies)
        return {"success": status.success, "failure": status.failure, "reason": status.failure_reason,
                **status.state}


def test_key_sequence_in_order_with_releases_succeeds():
    k = Keyboard()
    targets = [int(t) for t in k.info["target_keys"]]
    assert len(targets) == 3 and len(set(targets)) == 3
    for i, key in enumerate(targets):
        state = k.set_keys({key: 1.0})
        assert not state["failure"] and not state["success"]
        state = k.set_keys({})
        assert state["keys_done"] == i + 1
    assert state["success"] and state["next_key"] == -1


@pytest.mark.parametrize("mistake", ["wrong key", "out of order", "no release", "again"])
def test_key_sequence_mistakes_fail(mistake):
    k = Keyboard()
    a, b, _ = (int(t) for t in k.info["target_keys"])
    other = next(key for key in range(ROWS * COLS) if key not in k.info["target_keys"])
    if mistake == "wrong key":
        state = k.set_keys({other: 1.0})
    elif mistake == "out of order":
        state = k.set_keys({b: 1.0})
    elif mistake == "no release":
        k.set_keys({a: 1.0})
        state = k.set_keys({a: 1.0, b: 1.0})
    else:
        k.set_keys({a: 1.0})
        k.set_keys({})
        state = k.set_keys({a: 1.0})
    assert state["failure"] and not state["success"]
    assert "pressed" in state["reason"]


def test_half_presses_do_not_count_and_partial_presses_of_others_are_allowed():
    k = Keyboard()
    a = int(k.info["target_keys"][0])
    other = next(key for key in range(ROWS * COLS) if key not in k.info["target_keys"])
    state = k.set_keys({a: 0.4, other: 0.3})
    assert state["keys_done"] == 0 and not state["failure"]


def test_next_key_is_flagged_in_the_cloud_and_moves_on():
    env = gym.make("KITE/KeyboardPress-WujiHand-v0", task_options={"num_keys": 2})
    obs, info = env.reset(seed=0)
    assert env.unwrapped.task.feature_names == ("next_key",)
    expert = kite_envs.make_expert(env)
    expert.reset()
    flagged = [int(obs["point_features"][:, 1].sum())]
    nexts = [info["next_key"]]
    done = False
    while not done:
        obs, _, terminated, truncated, info = env.step(expert.act(obs))
        flagged.append(int(obs["point_features"][:, 1].sum()))
        nexts.append(info["next_key"])
        done = terminated or truncated
    assert info["is_success"]
    targets = [int(t) for t in info["target_keys"]]
    assert [n for i, n in enumerate(nexts) if i == 0 or n != nexts[i - 1]] == targets + [-1]
    assert flagged[0] > 0 and flagged[-1] == 0  # nothing flagged once the sequence is done


def test_num_keys_option_is_checked():
    with pytest.raises(ValueError, match="num_keys must be an int from 1 to 30"):
        make_task("KeyboardPress", num_keys=0)
    with pytest.raises(TypeError, match="task CubePick: .*takes no arguments"):
        make_task("CubePick", num_keys=3)


def test_pump_pressed_without_a_hold_is_no_success():
    """The head pushed to the bottom and let up by the stick alone, jaws open: no stroke."""
    env = gym.make("KITE/BottlePump-Composite-v0", **SMALL)
    env.reset(seed=1)
    u = env.unwrapped
    task = u.task
    for depth in (0.5, 1.0, 1.0, 0.5, 0.0):
        u.data.qpos[task._pump_qadr] = -depth * PUMP_TRAVEL
        mujoco.mj_forward(u.model, u.data)
        status = task.evaluate(u.model, u.data, u.contacts.extract(u.data), u._robot_bodies)
        assert not status.success and not status.state["held"]
    assert status.state["stroke"] == "ready"


def test_the_plain_gripper_is_refused_for_the_pump_with_a_reason():
    gripper = kite_envs.embodiments.load("Gripper")
    assert "needs a robot with at least 3 separately moving parts" in make_task("BottlePump").refusal(gripper)
    assert make_task("BottlePump").refusal(kite_envs.embodiments.load("Composite")) == ""
    # the parts counted from the kinematics: jaws opposite, a stick no joint moves, fingers each
    counts = {name: moving_sides(kite_envs.embodiments.load(name))
              for name in ("Gripper", "Composite", "JawFinger", "BarrettHand", "AllegroHand", "WujiHand", "ShadowHand")}
    assert counts == {"Gripper": 2, "Composite": 3, "JawFinger": 3, "BarrettHand": 3, "AllegroHand": 4,
                      "WujiHand": 5, "ShadowHand": 5}
    with pytest.raises(ValueError, match="at least 3 separately moving parts"):
        KiteEnv("BottlePump", "Gripper")


def test_expert_pumps_while_holding():
    env = gym.make("KITE/BottlePump-WujiHand-v0", **SMALL)
    expert = kite_envs.make_expert(env)
    obs, info = env.reset(seed=7)
    expert.reset()
    strokes, held_at_bottom = [], []
    done = False
    while not done:
        obs, _, terminated, truncated, info = env.step(expert.act(obs))
        strokes.append(info["stroke"])
        if info["pump_press"] >= 0.8:
            held_at_bottom.append(info["held"])
        done = terminated or truncated
    assert info["is_success"] and strokes[-1] == "done"
    assert any(held_at_bottom)  # the stroke's bottom is reached while holding
    assert info["tilt"] < np.radians(15)


def test_bottle_hold_shows_in_the_contact_ground_truth():
    """A finger resting on the neck flickers in and out of MuJoCo's contacts; the info's
    contact set includes the near-touches the hold counts, so a held frame shows the hold."""
    env = gym.make("KITE/BottlePump-WujiHand-v0", **SMALL)
    expert = kite_envs.make_expert(env)
    obs, info = env.reset(seed=7)
    expert.reset()
    held, shown = 0, 0
    done = False
    while not done:
        obs, _, terminated, truncated, info = env.step(expert.act(obs))
        if info["held"]:
            held += 1
            horizontal = info["contact_normals"][:, :2]
            horizontal = horizontal[np.linalg.norm(horizontal, axis=1) > 0.3]
            horizontal /= np.linalg.norm(horizontal, axis=1, keepdims=True)
            shown += bool(len(horizontal) >= 2 and (horizontal @ horizontal.T).min() <= np.cos(np.radians(120)))
        done = terminated or truncated
    assert held >= 10
    assert shown >= 0.8 * held  # opposite-side contacts in (almost) every held frame
