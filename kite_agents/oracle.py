"""``oracle``: the true intent of a replayed source expert, fed to the target's decoder.

Privileged (the decoder's upper bound, the paper's Oracle Intent ablation): at reset it
plays the whole episode of the same seed with the source robot's scripted expert in a
sandbox env, turns that episode's contact sets into intent labels exactly as the policy's
training does (:mod:`kite_agents.labels`), and at each step feeds E(label) of the next
frame to the target's decoder (with the FK refinement, as ``kite``). pi is bypassed.

The replay waits for the target at the end of each stage of a multi-stage task
(:meth:`kite_envs.tasks.base.Task.progress`: KeyboardPress's keys, BottlePump's press and
let-up): while the target has
completed fewer stages than the source had at the next frame, the frame stays at the last
one of the stage the target is in, and a target ahead skips to its stage's first frame.
Replayed by the clock alone, a decoder that took longer over a key than the source's
expert was asked for the next key before it had pressed this one. With ``wait_mm`` > 0
(``kite-eval --agent-opt wait_mm=40``) it also holds its frame while the hand is on its
way, as ``kite`` does (:class:`kite_agents.pacing.HandPacing`); the default replays
without. ``let_up`` (``--agent-opt let_up=presses``): the labels' let-up rule, as
``kite-train policy --let-up`` (:func:`kite_agents.labels.pushed`). Its default here stays
"all", the rule every committed ``oracle`` figure was measured with (pi's labels follow
only presses out by default; on CubePick the oracle lifted 17 / 11 of 20 with "presses"
and 17 / 10 with "all", Barrett / Allegro, validation seeds; KeyboardPress's labels are
the same under both).
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
import torch

import kite_envs
from kite_agents.canonical import canonicalize
from kite_agents.checkpoints import combined_digest
from kite_agents.labels import check_let_up, episode_labels
from kite_agents.models import load_deployment
from kite_agents.pacing import WAIT_STEPS, HandPacing


def replay_frame(stages: np.ndarray, frame: int, stage: int) -> int:
    """The source frame to replay next, after ``frame`` (-1 before the first), for a target
    that has completed ``stage`` stages; ``stages`` (F,): the source's completed stages at
    each frame. One frame on, but kept within the frames at which the source had completed
    as many (waiting at the last of them, or skipping to the first)."""
    frame = min(frame + 1, len(stages) - 1)
    same = np.flatnonzero(stages == stage)
    if len(same):
        frame = int(min(max(frame, same[0]), same[-1]))
    return frame


class OracleAgent:
    name = "oracle"
    privileged = True

    def __init__(self, env: Any, *, source: str | None = None, refine: bool = True, wait_mm: float = 0.0,
                 wait_steps: int = WAIT_STEPS, let_up: str = "all") -> None:
        self.let_up = check_let_up(let_up)  # before the decoders load: a typo fails at once
        parts = load_deployment(env, source, refine)
        self.task, self.source, self.encoder, self.decoder = parts.task, parts.source, parts.encoder, parts.decoder
        self.version = kite_envs.__version__
        self.checkpoint = combined_digest([parts.encoder_digest, self.decoder.digest])
        self._sandbox = gym.make(f"KITE/{self.task}-{self.source}-v0", num_points=16, camera_resolution=4)
        self._expert = kite_envs.make_expert(self._sandbox)
        self._env = env.unwrapped
        self._z: torch.Tensor | None = None
        self._stages = np.zeros(1, dtype=np.int64)
        self._frame = -1
        self.pacing = HandPacing(self.decoder, wait_mm, wait_steps)

    def source_labels(self, seed: int) -> np.ndarray:
        """(F, K, 8) intent labels of the source expert's sandbox episode of ``seed``."""
        return self.source_episode(seed)[0]

    def source_episode(self, seed: int) -> tuple[np.ndarray, np.ndarray]:
        """The labels (F, K, 8) and each frame's completed stages (F,) of the source's episode."""
        obs, info = self._sandbox.reset(seed=seed)
        self._expert.reset(seed)
        task = self._sandbox.unwrapped.task
        frames = [canonicalize(info["contact_points"], info["contact_normals"])]
        stages = [task.progress()]
        done = False
        while not done:
            obs, _r, terminated, truncated, info = self._sandbox.step(self._expert.act(obs))
            frames.append(canonicalize(info["contact_points"], info["contact_normals"]))
            stages.append(task.progress())
            done = terminated or truncated
        return episode_labels(np.stack(frames), self.let_up), np.array(stages, dtype=np.int64)

    @torch.no_grad()
    def reset(self, seed: int) -> None:
        labels, self._stages = self.source_episode(seed)
        self._z = self.encoder(torch.from_numpy(labels))
        self._frame = -1
        self.decoder.reset()
        self.pacing.reset()

    def act(self, observation: dict[str, np.ndarray]) -> np.ndarray:
        if self._z is None:
            raise RuntimeError("call agent.reset(seed) after env.reset before act()")
        if not self.pacing.hold(observation["qpos"]) or self._frame < 0:
            self._frame = replay_frame(self._stages, self._frame, self._env.task.progress())
        return self.decoder.decode(observation["qpos"], self._z[self._frame]).astype(np.float32)
