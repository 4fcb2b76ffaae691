"""``oracle``: the true intent of a replayed source expert, fed to the target's decoder.

Privileged (the decoder's upper bound, the paper's Oracle Intent ablation): at reset it
plays the whole episode of the same seed with the source robot's scripted expert in a
sandbox env, turns that episode's contact sets into intent labels exactly as the policy's
training does (:mod:`kite_agents.labels`), and at step t feeds E(label_t) to the target's
decoder (with the FK refinement, as ``kite``). pi is bypassed.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
import torch

import kite_envs
from kite_agents.canonical import canonicalize
from kite_agents.checkpoints import combined_digest
from kite_agents.labels import episode_labels
from kite_agents.models import load_deployment


class OracleAgent:
    name = "oracle"
    privileged = True

    def __init__(self, env: Any, *, source: str | None = None, refine: bool = True) -> None:
        parts = load_deployment(env, source, refine)
        self.task, self.source, self.encoder, self.decoder = parts.task, parts.source, parts.encoder, parts.decoder
        self.version = kite_envs.__version__
        self.checkpoint = combined_digest([parts.encoder_digest, self.decoder.digest])
        self._sandbox = gym.make(f"KITE/{self.task}-{self.source}-v0", num_points=16, camera_resolution=4)
        self._expert = kite_envs.make_expert(self._sandbox)
        self._z: torch.Tensor | None = None
        self._step = 0

    def source_labels(self, seed: int) -> np.ndarray:
        """(F, K, 8) intent labels of the source expert's sandbox episode of ``seed``."""
        obs, info = self._sandbox.reset(seed=seed)
        self._expert.reset(seed)
        frames = [canonicalize(info["contact_points"], info["contact_normals"])]
        done = False
        while not done:
            obs, _r, terminated, truncated, info = self._sandbox.step(self._expert.act(obs))
            frames.append(canonicalize(info["contact_points"], info["contact_normals"]))
            done = terminated or truncated
        return episode_labels(np.stack(frames))

    @torch.no_grad()
    def reset(self, seed: int) -> None:
        self._z = self.encoder(torch.from_numpy(self.source_labels(seed)))
        self._step = 0
        self.decoder.reset()

    def act(self, observation: dict[str, np.ndarray]) -> np.ndarray:
        if self._z is None:
            raise RuntimeError("call agent.reset(seed) after env.reset before act()")
        z = self._z[min(self._step, len(self._z) - 1)]
        self._step += 1
        return self.decoder.decode(observation["qpos"], z).astype(np.float32)
