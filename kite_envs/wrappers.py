"""Wrappers for RL libraries."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
from gymnasium import spaces


class NormalizedAction(gym.ActionWrapper):
    """Actions in [-1, 1]^n mapped linearly onto the joint limits (-1 = lower, +1 = upper).

    The wrapped env still clips and rate-limits; this only rescales, so an RL library's
    Gaussian policy works in a unit box. ``reverse_action`` maps joint targets back.
    """

    def __init__(self, env: gym.Env) -> None:
        super().__init__(env)
        box = env.action_space
        if not isinstance(box, spaces.Box):
            raise TypeError(f"NormalizedAction needs a Box action space, got {box}")
        self._low = box.low.astype(np.float64)
        self._half = (box.high.astype(np.float64) - self._low) / 2
        self.action_space = spaces.Box(-1.0, 1.0, shape=box.shape, dtype=np.float32)

    def action(self, action: np.ndarray) -> np.ndarray:
        a = np.asarray(action, dtype=np.float64)
        if a.shape != self.action_space.shape:
            raise ValueError(f"action has shape {a.shape}; expected {self.action_space.shape}")
        return (self._low + (np.clip(a, -1.0, 1.0) + 1.0) * self._half).astype(np.float32)

    def reverse_action(self, action: np.ndarray) -> np.ndarray:
        return ((np.asarray(action, dtype=np.float64) - self._low) / self._half - 1.0).astype(np.float32)
