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
