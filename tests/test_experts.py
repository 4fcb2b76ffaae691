"""Scripted experts: success on every env (small sample), on an imported URDF hand, API errors.

The 100-seed table for every registered env is a benchmark: ``kite-bench experts``.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import kite_envs
from conftest import EXPERT_KNOWN_GAPS
from kite_envs.embodiments.examples import three_finger_urdf

BUILTIN_IDS = [i for i in kite_envs.env_ids() if i.split("/")[1].split("-")[1] in kite_envs.embodiments.names()]
TASKS = tuple(kite_envs.TASKS)


def run_expert(env_id: str, seeds) -> list[bool]:
    env = gym.make(env_id)
    expert = kite_envs.make_expert(env)
    results = []
    for seed in seeds:
        obs, info = env.reset(seed=seed)
        expert.reset()
        done = False
        while not done:
            action = expert.act(obs)
            assert env.action_space.contains(action)
            obs, _, terminated, truncated, info = env.step(action)
            done = terminated or truncated
        results.append(bool(info["is_success"]))
    return results


@pytest.mark.parametrize("env_id", [pytest.param(i, marks=pytest.mark.xfail(reason=EXPERT_KNOWN_GAPS[i], strict=True))
                                    if i in EXPERT_KNOWN_GAPS else i for i in BUILTIN_IDS])
def test_expert_succeeds(env_id):
    assert all(run_expert(env_id, seeds=(500, 501, 502)))


@pytest.fixture(scope="module")
def urdf_hand(tmp_path_factory):
    return kite_envs.register_embodiment(three_finger_urdf(tmp_path_factory.mktemp("hand")), name="TestTriHand")


@pytest.mark.parametrize("task", TASKS)
def test_expert_drives_an_imported_urdf_hand(urdf_hand, task):
    env_id = f"KITE/{task}-TestTriHand-v0"
    assert env_id in kite_envs.env_ids()
    assert all(run_expert(env_id, seeds=(0, 1, 2)))


def test_act_before_reset_is_an_error():
    expert = kite_envs.make_expert(gym.make("KITE/CubePick-Gripper-v0"))
    with pytest.raises(RuntimeError, match="call expert.reset"):
        expert.act(None)


def test_expert_reads_the_episode_not_a_script():
    """Different seeds put the key elsewhere: the expert's first press target moves with it."""
    env = gym.make("KITE/KeyboardPress-Gripper-v0")
    expert = kite_envs.make_expert(env)
    finals = []
    for seed in (0, 1):
        env.reset(seed=seed)
        expert.reset()
        finals.append(expert._plan[-1][0][:2].copy())
    assert np.linalg.norm(finals[0] - finals[1]) > 0.005


def test_the_hold_search_offers_its_first_round_first_and_repeats_no_candidate():
    """The wider round of the hold-and-press search only follows the first (so robots whose
    first round succeeds keep their plans) and adds no candidate already offered."""
    from kite_envs.env import KiteEnv
    from kite_envs.experts.hold_press import KEEP_FIRST, canonical_shape, hold_press_candidates, hold_press_search

    env = KiteEnv("BottlePump", "Composite", num_points=16, camera_resolution=8)
    env.reset(seed=0)
    shape = canonical_shape(env.task.expert_goals(env.model, env.data)[0])
    first = hold_press_candidates(env.embodiment, shape, keep=KEEP_FIRST)
    offered = list(hold_press_search(env.embodiment, shape))
    assert all(a is b for a, b in zip(offered, first)) and len(offered) > len(first)
    keys = [(c.links, c.overshoot, c.squeeze.round(9).tobytes()) for c in offered]
    assert len(set(keys)) == len(keys)


def test_clear_sectors_keep_a_margin_and_wrap_round():
    """A sweep blocked at -60..-30 and 90..100 degrees gives two sectors 15 degrees inside
    the clear runs, the second running on through 180 (a hold may turn across the back)."""
    from kite_envs.experts.hold_press import clear_sectors

    deg = np.arange(-180, 180, 5)
    turns = np.radians(deg.astype(float))
    clear = ~((deg >= -60) & (deg <= -30)) & ~((deg >= 90) & (deg <= 100))
    sectors = np.degrees(clear_sectors(turns, clear, margin=np.radians(15.0)))
    assert np.allclose(sectors, [[-10.0, 70.0], [120.0, 280.0]])
    assert np.allclose(clear_sectors(turns, np.ones_like(clear)), [[-np.pi, np.pi]])
    assert clear_sectors(turns, np.zeros_like(clear)).shape == (0, 2)
    narrow = np.zeros_like(clear)
    narrow[10:13] = True  # 10 degrees clear: no room for the margin
    assert clear_sectors(turns, narrow, margin=np.radians(15.0)).shape == (0, 2)


def test_steady_turn_keeps_the_canonical_heading_where_a_sector_allows():
    from kite_envs.experts.hold_press import steady_turn

    def wrapped(a):
        return (a + np.pi) % (2 * np.pi) - np.pi

    sectors = np.array([[-0.5, 0.5], [2.5, 3.5]])
    assert abs(wrapped(steady_turn(0.3, sectors))) < 1e-9  # turn -0.3: clear, world yaw 0
    assert abs(wrapped(steady_turn(3.0, sectors))) < 1e-9  # turn -3.0 = 3.28, in the wrapping sector
    assert np.isclose(steady_turn(1.5, sectors), 1.5 - 0.5)  # turn -1.5 blocked: the nearest end, -0.5
    assert steady_turn(1.5, None) == 1.5  # no sweep: with the object's heading


def test_the_bottle_hold_keeps_its_heading_where_the_nozzle_allows():
    """The nozzle points anywhere; the hold turns with it only as far as the sandbox found
    the hand blocked, so the wrist's bearing round the bottle varies far less than the
    nozzle's heading, and the expert still succeeds (a demonstration a learner can follow
    without reading the nozzle's heading from a few cloud points)."""
    from kite_envs.experts.hold_press import hold_press_plan

    env = gym.make("KITE/BottlePump-WujiHand-v0")
    expert = kite_envs.make_expert(env)
    headings, bearings, follow = [], [], []
    for seed in range(500, 516):
        env.reset(seed=seed)
        expert.reset()
        goal = env.unwrapped.task.expert_goals(env.unwrapped.model, env.unwrapped.data)[0]
        squeeze = expert._plan[4][0]  # high, above, pre, touch, squeeze
        centre = goal.hold.centre[:2]
        headings.append(goal.yaw)
        bearings.append(np.arctan2(squeeze[1] - centre[1], squeeze[0] - centre[0]))
        old = hold_press_plan(expert.embodiment, goal, _hold(env))[4].q  # turned with the nozzle
        follow.append(np.arctan2(old[1] - centre[1], old[0] - centre[0]))

    def concentration(angles):
        return float(np.abs(np.mean(np.exp(1j * np.asarray(angles)))))

    assert concentration(bearings) > concentration(follow) + 0.3, (concentration(bearings), concentration(follow))
    assert np.allclose(np.unwrap(np.array(follow) - headings), np.unwrap(np.array(follow) - headings)[0], atol=1e-6)
    assert all(run_expert("KITE/BottlePump-WujiHand-v0", seeds=range(500, 506)))


def _hold(env):
    from kite_envs.experts.hold_press import HoldPress, canonical_shape, hold_press_search, sandbox_hold_press_plan
    from kite_envs.experts.plans import verified

    env = env.unwrapped
    shape = canonical_shape(env.task.expert_goals(env.model, env.data)[0])
    return verified(env, "hold_press", shape.key(), HoldPress, lambda: hold_press_search(env.embodiment, shape),
                    sandbox_hold_press_plan)
