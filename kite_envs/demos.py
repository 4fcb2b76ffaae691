"""``kite-demos``: record scripted-expert demonstrations as Minari datasets.

    kite-demos --task CubePick --embodiment Gripper --episodes 100
    kite-demos --task KeyboardPress --embodiment WujiHand --episodes 20 --data-path ./datasets
    kite-demos --task CubePick --embodiment panda.urdf --root-link panda_hand --episodes 10

The dataset id is ``kite/<task>-<embodiment>-expert-v<version>`` in lower case, e.g.
``kite/cubepick-gripper-expert-v1``, the version being the expert's on the task
(:data:`DATASET_VERSIONS`: BottlePump's are v2); an existing one is only replaced with
``--overwrite``. ``--embodiment`` is a built-in name or alias, or a URDF/MJCF file
(imported like :func:`kite_envs.register_embodiment`, with ``--root-link``,
``--package-dir``, ``--mount-rpy``, ``--inertia-from-geometry``).

Each episode stores, per frame: the observation (point cloud, point features, qpos),
the action, reward, termination/truncation, and in ``infos`` the contact set padded to
``MAX_CONTACTS`` (``contact_points`` (K, 3), ``contact_normals`` (K, 3),
``contact_count``, ``contact_links`` = index into the dataset's link names or -1),
``is_success`` and the task's numeric privileged state. (v1: the contact sets include a
task's near-touches, see :mod:`kite_envs.env`; v0 datasets lack BottlePump's hold.) Seeds are ``seed_start ..``
(demonstration range, see :mod:`kite_envs.seeds`); every episode's seed is stored.
``--action-noise M`` records with noise injected into the executed wrist targets and
the expert's own targets as the actions (DART, :class:`ActionNoise`; id
``kite/<task>-<embodiment>-expert-noise<mm>mm-v1``), for behaviour cloning.

Link names: ``link_names(dataset)`` (also ``dataset.storage.metadata["link_names"]``)
is the tuple that ``contact_links`` indexes::

    names = demos.link_names(dataset)
    episode = next(dataset.iterate_episodes())
    k = episode.infos["contact_count"][t]
    touching = [names[i] for i in episode.infos["contact_links"][t][:k]]

Format: Minari (Farama's offline-RL dataset standard), HDF5 storage (``h5py``), written
with ``minari.create_dataset_from_buffers`` (no JAX needed). Datasets go to
``--data-path`` or Minari's default (``$MINARI_DATASETS_PATH``, else ``~/.minari/datasets``).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from typing import Any

import gymnasium as gym
import numpy as np
from tqdm import tqdm

import kite_envs
from kite_envs.embodiments.arguments import add_robot_file_arguments, given, robot_file_options
from kite_envs.seeds import TRAIN_SEED_END

MAX_CONTACTS = 32
INSTALL_HINT = 'kite-demos needs Minari and h5py: pip install -e ".[demos]" (or pip install "kite-suite[demos]")'


class DatasetExistsError(FileExistsError):
    """The dataset id is taken; pass ``overwrite=True`` (``--overwrite``) to replace it."""


def _minari():
    try:
        import minari
    except ImportError as err:
        raise ImportError(INSTALL_HINT) from err
    return minari


def link_names(dataset: Any) -> tuple[str, ...]:
    """The robot link names that a dataset's ``infos["contact_links"]`` index into
    (index i -> ``link_names(dataset)[i]``; -1 marks padding rows)."""
    metadata = dataset.storage.metadata
    if "link_names" in metadata:
        return tuple(metadata["link_names"])
    return tuple(json.loads(metadata["description"])["link_names"])  # datasets written before the attribute


def episode_seeds(dataset: Any, episodes: int | None = None) -> list[int]:
    """The reset seed of each of the first ``episodes`` episodes (all by default): replaying
    ``env.reset(seed=s)`` gives an episode's scene again."""
    count = dataset.total_episodes if episodes is None else min(episodes, dataset.total_episodes)
    return [int(m["seed"]) for m in dataset.storage.get_episode_metadata(range(count))]


#: Dataset version per task, bumped when the expert's behaviour on it changes, so that
#: training never reads demonstrations of an older expert (v1: contact sets with
#: BottlePump's near-touches; BottlePump v2: the hold keeps one heading within its clear
#: turns instead of turning with the nozzle).
DATASET_VERSIONS = {"BottlePump": 2}


def dataset_id(task: str, embodiment: str, action_noise: float = 0.0) -> str:
    """``kite/<task>-<embodiment>-expert-v<version>`` in lower case (Minari's id form;
    version :data:`DATASET_VERSIONS`, default 1); with ``action_noise`` (m)
    ``kite/<task>-<embodiment>-expert-noise<mm>mm-v<version>``."""
    noise = f"-noise{1000 * action_noise:g}mm" if action_noise else ""
    return f"kite/{task.lower()}-{embodiment.lower()}-expert{noise}-v{DATASET_VERSIONS.get(task, 1)}"


NOISE_TIME_CONSTANT = 5.0  # control steps: the injected noise drifts, as a cloned policy's error does
NOISE_ROTATION_PER_M = 5.0  # rad of wrist-rotation noise per m of translation noise (1 cm -> 2.9 degrees)


class ActionNoise:
    """Noise injected into the executed wrist targets while the label stays the expert's
    (DART, Laskey et al. 2017): the demonstrations then show how the expert's absolute
    joint targets bring a hand that is off its plan back onto it, the states a cloned
    policy reaches by its own errors. A stationary Ornstein-Uhlenbeck process per wrist
    joint (time constant :data:`NOISE_TIME_CONSTANT` steps): ``sigma`` m on the three
    translations, ``sigma *`` :data:`NOISE_ROTATION_PER_M` rad on the three rotations; the
    hand joints are left clean. Seeded by the episode seed; with ``clip`` (an embodiment's
    :meth:`clip`) the noisy targets are kept within the joint limits."""

    def __init__(self, sigma: float, seed: int, clip: Any = None) -> None:
        self.clip = clip
        self.scale = sigma * np.array([1.0, 1.0, 1.0] + [NOISE_ROTATION_PER_M] * 3)
        self.rng = np.random.default_rng([seed, 0xDA27])
        self.decay = float(np.exp(-1.0 / NOISE_TIME_CONSTANT))
        self.state = self.scale * self.rng.standard_normal(6)

    def __call__(self, action: np.ndarray) -> np.ndarray:
        self.state = self.decay * self.state + np.sqrt(1 - self.decay ** 2) * self.scale * self.rng.standard_normal(6)
        noisy = np.array(action, dtype=np.float64)
        noisy[:6] += self.state
        if self.clip is not None:
            noisy = self.clip(noisy)
        return noisy.astype(np.asarray(action).dtype)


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


def record_episode(env: gym.Env, expert: Any, seed: int, link_index: dict[str, int], action_noise: float = 0.0):
    """One expert episode as a ``minari`` ``EpisodeBuffer``; also returns its success.
    With ``action_noise`` (m, see :class:`ActionNoise`) the env executes the noisy
    targets and the buffer stores the expert's own as the actions."""
    from minari.data_collector import EpisodeBuffer

    obs, info = env.reset(seed=seed)
    expert.reset()
    noise = ActionNoise(action_noise, seed, env.unwrapped.embodiment.clip) if action_noise else None
    observations, infos = [obs], [_frame_info(info, link_index)]
    actions, rewards, terminations, truncations = [], [], [], []
    done = False
    while not done:
        action = expert.act(obs)
        obs, reward, terminated, truncated, info = env.step(noise(action) if noise else action)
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
           dataset_name: str | None = None, overwrite: bool = False, action_noise: float = 0.0) -> Any:
    """Record ``episodes`` expert episodes and write them as a Minari dataset (returned).

    ``action_noise`` (m; default 0): record with noise injected into the executed wrist
    targets, the expert's own targets stored as the actions (:class:`ActionNoise`); the
    default id then says so (:func:`dataset_id`).

    ``embodiment``: a registered name (built-in or imported). The dataset id is
    ``dataset_name`` or :func:`dataset_id`; an existing one raises
    :class:`DatasetExistsError` before anything is recorded, unless ``overwrite``.
    The robot's link names are stored as the dataset attribute ``link_names``
    (:func:`link_names`).

    Raises:
        ImportError: Minari is not installed (the message names the install command).
        ValueError: ``episodes`` < 1, seeds outside the demonstration range, or a
            negative ``action_noise``.
        DatasetExistsError: the id is taken and ``overwrite`` is False.
    """
    minari = _minari()
    if not isinstance(episodes, int) or episodes < 1:
        raise ValueError(f"episodes must be a positive int, got {episodes!r}")
    if not action_noise >= 0:
        raise ValueError(f"action_noise must be >= 0 (m), got {action_noise!r}")
    if seed_start < 0 or seed_start + episodes > TRAIN_SEED_END:
        raise ValueError(f"demonstration seeds must lie in [0, {TRAIN_SEED_END}); evaluation seeds are reserved")
    if data_path:
        os.environ["MINARI_DATASETS_PATH"] = os.path.abspath(data_path)
    name = dataset_name or dataset_id(task, embodiment, action_noise)
    from minari.storage import get_dataset_path

    target = get_dataset_path(name)
    if target.exists() and not overwrite:
        raise DatasetExistsError(f"dataset {name} already exists ({target}); pass --overwrite (overwrite=True) "
                                 "to replace it, or --dataset-id for another id")
    env_id = f"KITE/{task}-{embodiment}-v0"
    env = gym.make(env_id, num_points=num_points)
    expert = kite_envs.make_expert(env)
    robot_links = env.unwrapped.embodiment.body_names
    link_index = {link: i for i, link in enumerate(robot_links)}
    buffers, successes, seed = [], 0, seed_start
    bar = tqdm(total=episodes, desc=f"{env_id} demos", disable=not progress)
    while len(buffers) < episodes:
        if seed >= TRAIN_SEED_END:
            raise RuntimeError("ran out of demonstration seeds")
        buffer, success = record_episode(env, expert, seed, link_index, action_noise)
        seed += 1
        successes += success
        if success or not only_success:
            buffers.append(buffer)
            bar.update(1)
        bar.set_postfix(success=f"{successes}/{seed - seed_start}")
    bar.close()
    if target.exists():
        minari.delete_dataset(name)
    description = json.dumps({"env_id": env_id, "link_names": list(robot_links), "max_contacts": MAX_CONTACTS,
                              "seeds": [seed_start, seed - 1], "only_success": only_success,
                              "expert_successes": successes, "expert_episodes": seed - seed_start,
                              "action_noise": action_noise})
    dataset = minari.create_dataset_from_buffers(
        dataset_id=name, buffer=buffers, env=env, algorithm_name="kite_envs.experts.ScriptedExpert",
        eval_env=env, author="KITE suite", code_permalink="kite_envs/demos.py", description=description,
        data_format="hdf5")
    dataset.storage.update_metadata({"link_names": list(robot_links)})
    return dataset


def load_or_record(task: str, embodiment: str, episodes: int, progress: bool = True,
                   action_noise: float = 0.0) -> Any:
    """The dataset :func:`dataset_id` of (task, embodiment, action_noise) if it holds at
    least ``episodes`` episodes, else a fresh recording of ``episodes`` (replacing it).
    What training commands use so that a fresh machine needs no separate step. Noisy
    recordings keep their successful episodes only (a failed one is the noise's doing)."""
    minari = _minari()
    name = dataset_id(task, embodiment, action_noise)
    try:
        dataset = minari.load_dataset(name)
    except Exception:  # noqa: BLE001 - Minari raises several types for a missing dataset
        dataset = None
    if dataset is None or dataset.total_episodes < episodes:
        print(f"recording {episodes} expert demonstrations ({name})")
        dataset = record(task, embodiment, episodes, overwrite=True, progress=progress, action_noise=action_noise,
                         only_success=bool(action_noise))
    return dataset


def _positive(text: str) -> int:
    value = int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be at least 1, got {value}")
    return value


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="kite-demos", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--task", required=True, choices=list(kite_envs.TASKS))
    parser.add_argument("--embodiment", required=True,
                        help="built-in name or alias (case-insensitive), or a .urdf/.xml robot file")
    parser.add_argument("--episodes", type=_positive, default=100, help="episodes to keep (>= 1)")
    parser.add_argument("--seed-start", type=int, default=0)
    parser.add_argument("--num-points", type=_positive, default=512)
    parser.add_argument("--only-success", action="store_true", help="keep successful episodes only")
    parser.add_argument("--action-noise", type=float, default=0.0, metavar="M",
                        help="noise (m) injected into the executed wrist targets, the expert's targets kept as the "
                             "labels (DART; rotations get 5 rad per m); default 0")
    parser.add_argument("--data-path", help="folder for the dataset (default: Minari's)")
    parser.add_argument("--dataset-id", help="default: kite/<task>-<embodiment>-expert-v<version> in lower case, "
                                             "e.g. kite/cubepick-gripper-expert-v1")
    parser.add_argument("--overwrite", action="store_true", help="replace an existing dataset of that id")
    robot = parser.add_argument_group("robot files (when --embodiment is a path)")
    robot.add_argument("--embodiment-name", help="name of the imported robot (default: from the file name)")
    add_robot_file_arguments(robot)
    args = parser.parse_args(argv)
    try:
        _minari()
    except ImportError as err:
        print(f"kite-demos: error: {err}", file=sys.stderr)
        return 2
    try:
        text = args.embodiment
        if text.lower().endswith((".urdf", ".xml", ".mjcf")) or os.path.sep in text:
            name = kite_envs.register_embodiment(text, args.embodiment_name, **robot_file_options(args)).name
        else:
            if given(args):
                raise ValueError(f"{', '.join(given(args))} apply to robot files, not to the embodiment name {text!r}")
            name = kite_envs.embodiments.canonical_name(text)
        dataset = record(args.task, name, args.episodes, args.seed_start, args.num_points, args.only_success,
                         args.data_path, dataset_name=args.dataset_id, overwrite=args.overwrite,
                         action_noise=args.action_noise)
    except (ValueError, DatasetExistsError, gym.error.Error) as err:  # RobotFileError is a ValueError
        print(f"kite-demos: error: {err}", file=sys.stderr)
        return 2
    print(f"wrote {dataset.spec.dataset_id}: {dataset.total_episodes} episodes, {dataset.total_steps} steps "
          f"({dataset.spec.data_path})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
