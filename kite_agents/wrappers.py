"""Gymnasium wrappers that put any ``KITE/...`` env in intent space.

    env = gym.make("KITE/KeyboardPress-AllegroHand-v0")
    env = ProprioceptionFree(IntentAction(env))      # actions: z (64,), observations: no qpos

:class:`IntentAction` replaces the action space by the intent space: an action is an
intent z, which the target robot's decoder (trained from its kinematic model alone,
:mod:`kite_agents.models`) turns into joint targets from the current joint state. Any RL
or imitation library then works in the same space on every robot.
:class:`ProprioceptionFree` drops ``qpos`` from the observation, so a policy cannot
learn one robot's joint semantics.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
import torch
from gymnasium import spaces

from kite_agents.encoder import INTENT_DIM
from kite_agents.models import IntentDecoder, load_decoder

INTENT_BOUND = 10.0  # |z_i| bound of the intent action space (E's outputs lie well inside it)


class IntentAction(gym.ActionWrapper, gym.utils.RecordConstructorArgs):
    """Actions are intents z (``Box(-INTENT_BOUND, INTENT_BOUND, (64,))``), decoded to joint targets.

    Args:
        env: a ``KITE/...`` env (wrapped or not).
        decoder: the target's deployed decoder; default the shipped/user checkpoint of
            ``env.unwrapped.embodiment`` (:func:`kite_agents.models.load_decoder`).
        refine: with the default decoder, use the FK refinement (as the ``kite`` agent).
    """

    def __init__(self, env: gym.Env, decoder: IntentDecoder | None = None, refine: bool = True) -> None:
        gym.utils.RecordConstructorArgs.__init__(self, decoder=decoder, refine=refine)
        gym.ActionWrapper.__init__(self, env)
        self.decoder = decoder or load_decoder(env.unwrapped.embodiment, refine=refine)
        self.action_space = spaces.Box(-INTENT_BOUND, INTENT_BOUND, shape=(INTENT_DIM,), dtype=np.float32)

    def reset(self, **kwargs: Any):
        self.decoder.reset()
        return super().reset(**kwargs)

    def action(self, action: np.ndarray) -> np.ndarray:
        z = np.asarray(action, dtype=np.float32)
        if z.shape != self.action_space.shape:
            raise ValueError(f"intent action has shape {z.shape}; expected {self.action_space.shape}")
        if not np.all(np.isfinite(z)):
            raise ValueError("intent action contains NaN or inf")
        z = np.clip(z, -INTENT_BOUND, INTENT_BOUND)
        q_t = self.env.unwrapped.robot_qpos
        return self.decoder.decode(q_t, torch.from_numpy(z)).astype(np.float32)


class ProprioceptionFree(gym.ObservationWrapper, gym.utils.RecordConstructorArgs):
    """The observation without ``qpos``: the object point cloud and its part flags only."""

    def __init__(self, env: gym.Env) -> None:
        gym.utils.RecordConstructorArgs.__init__(self)
        gym.ObservationWrapper.__init__(self, env)
        space = env.observation_space
        if not isinstance(space, spaces.Dict) or "qpos" not in space.spaces:
            raise TypeError(f"ProprioceptionFree needs a Dict observation space with 'qpos', got {space}")
        self.observation_space = spaces.Dict({k: v for k, v in space.spaces.items() if k != "qpos"})

    def observation(self, observation: dict[str, Any]) -> dict[str, Any]:
        return {k: v for k, v in observation.items() if k != "qpos"}
