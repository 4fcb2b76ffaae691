"""The KITE agent: z_t = pi(o_t, z_{t-1}); action = D_target(q_t, z_t).

``kite`` decodes with the FK refinement (:class:`kite_agents.models.IntentDecoder`) and
holds pi's latent while the hand is still on its way to the decoder's command
(:class:`kite_agents.pacing.HandPacing`); ``kite-paper`` uses the decoder's output as is,
as the paper does, and does not pace. The policy sees only
the object point cloud and its part flags (``point_cloud``, ``point_features``) and its
own previous latent; the decoder sees the joint state (``qpos``) and the intent.

Sources default to the grid's: CubePick from the Gripper, KeyboardPress and BottlePump
from the WujiHand. Policy, encoder and the target's decoder load from the shipped or
user checkpoints (:mod:`kite_agents.checkpoints`).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch

import kite_envs
from kite_agents.canonical import empty_patches
from kite_agents.checkpoints import combined_digest
from kite_agents.encoder import ContactEncoder
from kite_agents.models import load_deployment, load_policy
from kite_agents.pacing import WAIT_MM, WAIT_STEPS, HandPacing
from kite_agents.pointnet import pick_points
from kite_agents.policy import IntentPolicy

POLICY_POINTS = 256  # points of the cloud pi reads per step (a seeded subset; it was trained on 256)


class PolicyLoop:
    """pi run closed loop: its own previous latent z_{t-1} (E of no contacts at an episode
    start) and a cloud subsample seeded by the episode seed (with every flagged point in it
    for a pi trained ``--flagged-first``). Sees only the cloud and its part flags
    (:data:`POLICY_POINTS` points), never ``qpos``."""

    def __init__(self, policy: IntentPolicy, encoder: ContactEncoder) -> None:
        self.policy, self.encoder = policy, encoder
        with torch.no_grad():
            self._z_empty = encoder(torch.from_numpy(empty_patches((1,))))
        self.reset(0)

    def reset(self, seed: int) -> None:
        self.z = self._z_empty
        self._rng = np.random.default_rng(seed)

    @torch.no_grad()
    def step(self, observation: dict[str, np.ndarray]) -> torch.Tensor:
        """pi's patches (1, K, 8) for this observation; ``self.z`` becomes E(patches)."""
        points, features = observation["point_cloud"], observation["point_features"]
        pick = pick_points(features, POLICY_POINTS, self._rng, self.policy.flagged_first)
        p = torch.as_tensor(points[pick], dtype=torch.float32)[None]
        f = torch.as_tensor(features[pick], dtype=torch.float32)[None]
        patches = self.policy.patches(p, f, self.z)
        self.z = self.encoder(patches)
        return patches


class KiteAgent:
    """KITE zero-shot: a source-trained intent policy, the target's kinematic decoder.

    ``kite`` also waits for the hand (:class:`kite_agents.pacing.HandPacing`): while the
    hand is still on its way to the decoder's last command (more than ``wait_mm`` mm off
    and closing in), pi is not stepped and the decoder gets the same latent again, for at
    most ``wait_steps`` steps in a row; ``kite-paper`` does not wait (``wait_mm=0``).

    ``target_demos=N`` (``kite-eval --agent-opt target_demos=N``) loads the policy
    fine-tuned on N demonstrations of this env's robot instead (``kite-train policy
    --target ROBOT --target-demos N``): the few-shot study. The default, 0, is zero-shot.
    """

    name = "kite"
    privileged = False

    def __init__(self, env: Any, *, source: str | None = None, refine: bool = True, target_demos: int = 0,
                 wait_mm: float = WAIT_MM, wait_steps: int = WAIT_STEPS) -> None:
        parts = load_deployment(env, source, refine)
        self.task, self.source, self.encoder, self.decoder = parts.task, parts.source, parts.encoder, parts.decoder
        encoder_digest = parts.encoder_digest
        self.policy, meta, policy_digest = load_policy(self.task, self.source, encoder_digest,
                                                       env.unwrapped.embodiment.name, int(target_demos))
        self.version = f"{kite_envs.__version__}+{meta.get('kite_version', '?')}"
        self.checkpoint = combined_digest([encoder_digest, policy_digest, self.decoder.digest])
        if not refine:
            self.name = "kite-paper"
        self.loop = PolicyLoop(self.policy, self.encoder)
        self.pacing = HandPacing(self.decoder, wait_mm, wait_steps)

    def reset(self, seed: int) -> None:
        self.loop.reset(seed)
        self.decoder.reset()
        self.pacing.reset()

    def intent(self, observation: dict[str, np.ndarray]) -> torch.Tensor:
        """z_t from the cloud and z_{t-1} (updates the agent's latent)."""
        self.loop.step(observation)
        return self.loop.z[0]

    def act(self, observation: dict[str, np.ndarray]) -> np.ndarray:
        # pi waits for the hand: the same latent again while the hand is on its way.
        z = self.loop.z[0] if self.pacing.hold(observation["qpos"]) else self.intent(observation)
        return self.decoder.decode(observation["qpos"], z).astype(np.float32)


def make_kite_paper(env: Any, *, source: str | None = None) -> KiteAgent:
    """``kite-paper``: KITE with the decoder's output as is (no FK refinement, no wait)."""
    return KiteAgent(env, source=source, refine=False, wait_mm=0.0)
