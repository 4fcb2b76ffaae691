"""``kite-demos``: record scripted-expert demonstrations as Minari datasets.

    kite-demos --task CubePick --embodiment Gripper --episodes 100
    kite-demos --task KeyboardPress --embodiment WujiHand --episodes 20 --data-path ./datasets

Each episode stores, per frame: the observation (point cloud, point features, qpos),
the action, reward, termination/truncation, and in ``infos`` the contact set padded to
``MAX_CONTACTS`` (``contact_points`` (K, 3), ``contact_normals`` (K, 3),
``contact_count``, ``contact_links`` = index into the dataset's ``link_names`` or -1),
``is_success`` and the task's numeric privileged state. Seeds are ``seed_start ..``
(demonstration range, see :mod:`kite_envs.seeds`); every episode's seed is stored.

Format: Minari (Farama's offline-RL dataset standard), HDF5 storage (``h5py``), written
with ``minari.create_dataset_from_buffers`` (no JAX needed). Datasets go to
``--data-path`` or Minari's default (``$MINARI_DATASETS_PATH``, else ``~/.minari/datasets``).
"""

from __future__ import annotations

import argparse
import json
import os
from typing import Any

import gymnasium as gym
import numpy as np
from tqdm import tqdm

import kite_envs
from kite_envs.seeds import TRAIN_SEED_END

MAX_CONTACTS = 32


def dataset_id(task: str, embodiment: str) -> str:
    """``kite/<task>-<embodiment>-expert-v0`` in lower case (Minari's id form)."""
    return f"kite/{task.lower()}-{embodiment.lower()}-expert-v0"


def _frame_info(info: dict[str, Any], link_index: dict[str, int]) -> dict[str, np.ndarray]:
    k = min(len(info["contact_points"]), MAX_CONTACTS)
    points = np.zeros((MAX_CONTACTS, 3))
    normals = np.zeros((MAX_CONTACTS, 3))
    links = np.full(MAX_CONTACTS, -1, dtype=np.int64)
    points[:k] = info["contact_points"][:k]
    normals[:k] = info["contact_normals"][:k]
    links[:k] = [link_index[name] for name in info["contact_links"][:k]]
    frame = {"contact_points": points, "contact_normals": normals, "contact_links": links,
             "contact_count": np.int64(k), "is_success": np.bool_(info["is_success"])}
    for key, value in info.items():
        if key in frame or key.startswith("contact_") or isinstance(value, (str, tuple)):
            continue
        frame[key] = np.asarray(value)
    return frame


def _stack(frames: list[dict[str, Any]]) -> dict[str, np.ndarray]:
    return {key: np.stack([f[key] for f in frames]) for key in frames[0]}


def record_episode(env: gym.Env, expert: Any, seed: int, link_index: dict[str, int]):
    """One expert episode as a ``minari`` ``EpisodeBuffer``; also returns its success."""
    from minari.data_collector import EpisodeBuffer

    obs, info = env.reset(seed=seed)
    expert.reset()
    observations, infos = [obs], [_frame_info(info, link_index)]
    actions, rewards, terminations, truncations = [], [], [], []
    done = False
    while not done:
        action = expert.act(obs)
        obs, reward, terminated, truncated, info = env.step(action)
        observations.append(obs)
        infos.append(_frame_info(info, link_index))
        actions.append(action)
        rewards.append(float(reward))
        terminations.append(bool(terminated))
        truncations.append(bool(truncated))
        done = terminated or truncated
    buffer = EpisodeBuffer(seed=seed, observations=_stack(observations), actions=np.stack(actions),
                           rewards=rewards, terminations=terminations, truncations=truncations,
                           infos=_stack(infos))
    return buffer, bool(info["is_success"])


def record(task: str, embodiment: str, episodes: int, seed_start: int = 0, num_points: int = 512,
           only_success: bool = False, data_path: str | None = None, progress: bool = True,
           dataset_name: str | None = None) -> Any:
    """Record ``episodes`` expert episodes and write them as a Minari dataset (returned)."""
    import minari

    if seed_start < 0 or seed_start + episodes > TRAIN_SEED_END:
        raise ValueError(f"demonstration seeds must lie in [0, {TRAIN_SEED_END}); evaluation seeds are reserved")
    if data_path:
        os.environ["MINARI_DATASETS_PATH"] = os.path.abspath(data_path)
    env_id = f"KITE/{task}-{embodiment}-v0"
    env = gym.make(env_id, num_points=num_points)
    expert = kite_envs.make_expert(env)
    link_names = env.unwrapped.embodiment.body_names
    link_index = {name: i for i, name in enumerate(link_names)}
    buffers, successes, seed = [], 0, seed_start
    bar = tqdm(total=episodes, desc=f"{env_id} demos", disable=not progress)
    while len(buffers) < episodes:
        if seed >= TRAIN_SEED_END:
            raise RuntimeError("ran out of demonstration seeds")
        buffer, success = record_episode(env, expert, seed, link_index)
        seed += 1
        successes += success
        if success or not only_success:
            buffers.append(buffer)
            bar.update(1)
        bar.set_postfix(success=f"{successes}/{seed - seed_start}")
    bar.close()
    name = dataset_name or dataset_id(task, embodiment)
    description = json.dumps({"env_id": env_id, "link_names": list(link_names), "max_contacts": MAX_CONTACTS,
                              "seeds": [seed_start, seed - 1], "only_success": only_success,
                              "expert_successes": successes, "expert_episodes": seed - seed_start})
    return minari.create_dataset_from_buffers(
        dataset_id=name, buffer=buffers, env=env, algorithm_name="kite_envs.experts.ScriptedExpert",
        eval_env=env, author="KITE suite", code_permalink="kite_envs/demos.py", description=description,
        data_format="hdf5")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="kite-demos", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--task", required=True, choices=list(kite_envs.TASKS))
    parser.add_argument("--embodiment", required=True, help="built-in name or alias")
    parser.add_argument("--episodes", type=int, default=100)
    parser.add_argument("--seed-start", type=int, default=0)
    parser.add_argument("--num-points", type=int, default=512)
    parser.add_argument("--only-success", action="store_true", help="keep successful episodes only")
    parser.add_argument("--data-path", help="folder for the dataset (default: Minari's)")
    parser.add_argument("--dataset-id", help="default: kite/<task>-<embodiment>-expert-v0")
    args = parser.parse_args(argv)
    name = kite_envs.embodiments.canonical_name(args.embodiment)
    dataset = record(args.task, name, args.episodes, args.seed_start, args.num_points, args.only_success,
                     args.data_path, dataset_name=args.dataset_id)
    print(f"wrote {dataset.spec.dataset_id}: {dataset.total_episodes} episodes, {dataset.total_steps} steps "
          f"({dataset.spec.data_path})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
