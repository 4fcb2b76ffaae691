"""``kite-nolatent``: the paper's ablation without the latent intent.

The decoder is conditioned on the canonical contacts themselves (the patches in E's
canonical order, normalised and flattened: :class:`FlatContacts`) instead of z = E(patches).
Everything else is ``kite``'s: the same source-trained pi proposes the patches (its
z_{t-1} input stays E's latent, as it was trained), the decoder sees only the joint state
and the contacts, and the same FK refinement moves its output toward the patches.

    kite-train decoders --no-latent --embodiments BarrettHand AllegroHand WujiHand Composite
    kite-eval --agent kite-nolatent --grid --episodes 20

Decoders train on the same synthetic triples as KITE's (:mod:`kite_agents.train_decoders`)
and are stored as ``decoder-nolatent-<robot>-<fingerprint>.safetensors``.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch
from torch import nn

import kite_envs
from kite_agents import checkpoints
from kite_agents.canonical import MAX_PATCHES, PATCH_DIM
from kite_agents.decoder import ActionDecoder
from kite_agents.encoder import EXTENT_SCALE, WORKSPACE_CENTRE, WORKSPACE_SCALE, normalise_patches, sort_patches
from kite_agents.kite import PolicyLoop
from kite_agents.models import IntentDecoder, _missing, canonical_source, load_encoder, load_policy
from kite_envs.embodiments.base import Embodiment

FLAT_DIM = MAX_PATCHES * PATCH_DIM


class FlatContacts(nn.Module):
    """The ablation's stand-in for E: patches (B, K, 8) -> (B, K * 8), the canonical order's
    rows normalised as E normalises them (padding rows zero). No parameters."""

    def forward(self, patches: torch.Tensor) -> torch.Tensor:
        ordered = sort_patches(patches)
        return (normalise_patches(ordered) * ordered[..., 7:8]).flatten(-2)


class FlatReadout(nn.Module):
    """The inverse of :class:`FlatContacts` (what the refinement reads the patches from)."""

    def forward(self, flat: torch.Tensor) -> torch.Tensor:
        rows = flat.reshape(*flat.shape[:-1], MAX_PATCHES, PATCH_DIM)
        centre = rows.new_tensor(WORKSPACE_CENTRE)
        present = rows[..., 7:8]
        return torch.cat([rows[..., :3] * WORKSPACE_SCALE + centre * present, rows[..., 3:6],
                          rows[..., 6:7] * EXTENT_SCALE, present], dim=-1)


def decoder_file(embodiment: Embodiment) -> str:
    return "decoder-nolatent-" + checkpoints.decoder_file(embodiment)[len("decoder-"):]


def load_decoder(embodiment: Embodiment, refine: bool = True) -> IntentDecoder:
    """The no-latent decoder of ``embodiment`` as deployed (with the FK refinement)."""
    name = decoder_file(embodiment)
    path = checkpoints.find(name)
    if path is None:
        raise _missing(f"(no-latent decoder {name})", f"kite-train decoders --no-latent --embodiments {embodiment.name}")
    groups, meta, digest = checkpoints.load(path)
    decoder = ActionDecoder(embodiment.joint_limits, width=int(meta.get("width", 256)), intent_dim=FLAT_DIM)
    decoder.load_state_dict(groups["decoder"])
    return IntentDecoder(embodiment, decoder, FlatReadout(), digest, refine)


class NoLatentAgent:
    """pi's patches -> the no-latent decoder (+ refinement). Not privileged."""

    name = "kite-nolatent"
    privileged = False

    def __init__(self, env: Any, *, source: str | None = None) -> None:
        base = env.unwrapped
        self.task = base.task.name
        self.source = canonical_source(self.task, source)
        self.decoder = load_decoder(base.embodiment)
        self.encoder, _readout, encoder_digest = load_encoder()
        self.policy, meta, policy_digest = load_policy(self.task, self.source, encoder_digest)
        self.flat = FlatContacts()
        self.version = f"{kite_envs.__version__}+{meta.get('kite_version', '?')}"
        self.checkpoint = checkpoints.combined_digest([encoder_digest, policy_digest, self.decoder.digest])
        self.loop = PolicyLoop(self.policy, self.encoder)  # pi's z_{t-1} input stays E's latent, as in training

    def reset(self, seed: int) -> None:
        self.loop.reset(seed)
        self.decoder.reset()

    @torch.no_grad()
    def act(self, observation: dict[str, np.ndarray]) -> np.ndarray:
        patches = self.loop.step(observation)
        return self.decoder.decode(observation["qpos"], self.flat(patches)[0]).astype(np.float32)
