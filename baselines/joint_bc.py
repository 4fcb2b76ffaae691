"""``joint_bc``: behaviour cloning in the source's joint space, run on any target by a naive joint map.

The baseline that shows what KITE's latent intent is for. Trained on the source's
expert demonstrations (:func:`kite_envs.demos.load_or_record`, seeds of the
demonstration range) with :mod:`kite_baselines.bc`: point cloud with part flags + source
``qpos`` -> source joint targets.

On a different target the policy runs through the naive map of the issue that asked for it:

- the six wrist joints are carried over as they are (every robot's wrist is the same
  6-DoF mount, :mod:`kite_envs.embodiments.wrist`);
- hand joint i of the source is hand joint i of the target, by index: extra target
  joints stay at their rest value (0, clipped into range), extra source joints are
  dropped; targets are clipped to the target's limits;
- the target's ``qpos`` goes the other way into the policy (source hand joints the
  target lacks read their rest value).

Train: ``kite-baselines train joint_bc --task CubePick --source Gripper``; evaluate:
``kite-eval --agent joint_bc --task CubePick --source Gripper --target AllegroHand``.
Few-shot (in-domain on N target demonstrations): ``kite-baselines train joint_bc --task
BottlePump --source AllegroHand --demos 10``, then ``kite-eval --agent joint_bc --agent-opt
demos=10 --task BottlePump --source AllegroHand --target AllegroHand``.
"""

from __future__ import annotations

from typing import Any

import numpy as np

import kite_envs
from kite_agents.models import canonical_source
from kite_baselines import bc
from kite_envs.embodiments.base import Embodiment

WRIST_JOINTS = 6
DEFAULT_DEMOS = 400


def checkpoint_name(task: str, source: str, demos: int = DEFAULT_DEMOS) -> str:
    """``joint_bc-<task>-<source>.safetensors`` for the default 400 demonstrations, else
    ``joint_bc-<task>-<source>-<demos>demos.safetensors`` (the few-shot study)."""
    suffix = "" if demos == DEFAULT_DEMOS else f"-{demos}demos"
    return f"joint_bc-{task}-{source}{suffix}.safetensors"


def rest(embodiment: Embodiment) -> np.ndarray:
    """(n,) the rest configuration the naive map pads with: zeros clipped into range."""
    return embodiment.clip(np.zeros(embodiment.num_joints))


def map_joints(q: np.ndarray, source: Embodiment, target: Embodiment) -> np.ndarray:
    """``q`` (source joints) in the target's joints by the naive map (module docstring)."""
    out = rest(target)
    out[:WRIST_JOINTS] = q[:WRIST_JOINTS]
    hands = min(source.num_joints, target.num_joints) - WRIST_JOINTS
    out[WRIST_JOINTS:WRIST_JOINTS + hands] = q[WRIST_JOINTS:WRIST_JOINTS + hands]
    return target.clip(out)


def train(task: str, source: str, demos: int = 400, steps: int = 2000, seed: int = 0,
          progress: bool = True, action_noise: float = 0.0, **recipe: Any) -> bc.Training:
    """Fit ``joint_bc`` for (task, source) on ``demos`` expert episodes of the source
    (``recipe``: :func:`bc.train`'s options; ``action_noise`` > 0: episodes recorded with
    that much noise (m) injected into the executed wrist targets, the expert's as labels,
    :class:`kite_envs.demos.ActionNoise`)."""
    from kite_envs import demos as demo_io

    dataset = demo_io.load_or_record(task, source, demos, progress=progress, action_noise=action_noise)
    frames = bc.dataset_frames(dataset, max_episodes=demos)
    return bc.train(frames, steps=steps, seed=seed, progress=progress, desc=f"joint_bc {task} {source}", **recipe)


class JointBCAgent:
    """Source-space BC through the naive joint map. Not privileged: it reads the cloud,
    its part flags and ``qpos`` (the target's, mapped into the source's joints).
    ``execute_steps``: targets of each predicted chunk executed before re-planning
    (:class:`~kite_baselines.bc.BCRunner`; default the task's, ``--agent-opt execute_steps=1``
    re-plans every step)."""

    name = "joint_bc"
    privileged = False

    def __init__(self, env: Any, *, source: str | None = None, demos: int = DEFAULT_DEMOS,
                 execute_steps: int | None = None) -> None:
        base = env.unwrapped
        self.task = base.task.name
        self.source = canonical_source(self.task, source)
        self.target_embodiment = base.embodiment
        self.source_embodiment = kite_envs.embodiments.load(self.source)
        name = checkpoint_name(self.task, self.source, int(demos))
        policy, meta, self.checkpoint = bc.load(
            name, f"kite-baselines train joint_bc --task {self.task} --source {self.source} --demos {demos}",
            self.name, self.task, self.source)
        if policy.num_features != env.observation_space["point_features"].shape[-1]:
            raise ValueError(f"{name} reads {policy.num_features} part flags; "
                             f"this env gives {env.observation_space['point_features'].shape[-1]}")
        self.version = f"{kite_envs.__version__}+bc{bc.BC_VERSION}"  # the code; each checkpoint records its own
        self._run = bc.BCRunner(policy, bc.execute_steps_for(self.task, execute_steps))

    def reset(self, seed: int) -> None:
        self._run.reset(seed)

    def act(self, observation: dict[str, np.ndarray]) -> np.ndarray:
        qpos = map_joints(np.asarray(observation["qpos"], np.float64), self.target_embodiment, self.source_embodiment)
        action = self._run(observation, qpos)
        return map_joints(action, self.source_embodiment, self.target_embodiment).astype(np.float32)
