"""Loading KITE's trained parts, and the decoder as deployed (MLP + FK refinement).

    encoder, readout, digest = load_encoder()
    decode = load_decoder(embodiment)          # IntentDecoder: decode(q_t, z) -> q_{t+1}
    policy, meta, digest = load_policy("CubePick", "Gripper")

A missing file raises :class:`kite_agents.interface.MissingCheckpointError` naming the
``kite-train`` command that makes it; an altered one
:class:`kite_agents.checkpoints.CheckpointError`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

from kite_agents import checkpoints
from kite_agents.decoder import ActionDecoder
from kite_agents.encoder import ContactEncoder, IntentReadout
from kite_agents.interface import MissingCheckpointError
from kite_agents.policy import IntentPolicy
from kite_agents.refine import realise
from kite_envs import embodiments
from kite_envs.embodiments.base import Embodiment


def _missing(what: str, command: str, task: str = "-") -> MissingCheckpointError:
    looked = ", ".join(str(d) for d in checkpoints.search_dirs())
    return MissingCheckpointError("kite", what, task, looked, command)


def load_encoder() -> tuple[ContactEncoder, IntentReadout, str]:
    """E and R, eval mode, with the file's sha256."""
    path = checkpoints.find(checkpoints.ENCODER_FILE)
    if path is None:
        raise _missing("(intent encoder)", "kite-train decoders")
    groups, _meta, digest = checkpoints.load(path)
    encoder, readout = ContactEncoder(), IntentReadout()
    encoder.load_state_dict(groups["encoder"])
    readout.load_state_dict(groups["readout"])
    return encoder.eval(), readout.eval(), digest


SWITCH_RATIO = 0.5


class IntentDecoder:
    """D_e as deployed: ``decode(q_t, z)`` -> q_{t+1} (n,), joint units.

    ``refine=True`` (the ``kite`` agent) moves the MLP's output with the FK refinement of
    :mod:`kite_agents.refine` toward the patches R(z); ``refine=False`` is the decoder's
    output as is (``kite-paper``). The refinement runs from ``q_t`` and from the MLP's
    output and keeps the solution from ``q_t`` unless the other realises the patches with
    less than :data:`SWITCH_RATIO` of its residual (a far start, a new contact set). It
    remembers which links served which patches, so a moving contact keeps its link
    (:func:`kite_agents.refine.assign`); :meth:`reset` forgets them.
    """

    def __init__(self, embodiment: Embodiment, decoder: ActionDecoder, readout: IntentReadout, digest: str,
                 refine: bool = True) -> None:
        self.embodiment, self.decoder, self.readout, self.digest = embodiment, decoder.eval(), readout, digest
        self.refine = refine
        self._previous: tuple[np.ndarray, np.ndarray] | None = None

    def reset(self) -> None:
        """Forget the last step's contact links (call at every episode start)."""
        self._previous = None

    @torch.no_grad()
    def decode(self, q_t: np.ndarray, z: torch.Tensor) -> np.ndarray:
        q_t = np.asarray(q_t, dtype=np.float64)
        q = self.decoder(torch.as_tensor(q_t, dtype=torch.float32)[None], z.reshape(1, -1))[0].numpy()
        q = q.astype(np.float64)
        if not self.refine:
            return self.embodiment.clip(q)
        patches = self.readout(z.reshape(1, -1))[0].numpy()
        from_state, state_cost, state_links = realise(self.embodiment, self.embodiment.clip(q_t), patches,
                                                      previous=self._previous)
        from_decoder, decoder_cost, decoder_links = realise(self.embodiment, q, patches, pair_search=False)
        # Continuity first: the decoder's start (possibly another wrist turn or other fingers)
        # is taken only when it realises the intent clearly better than moving on from q_t.
        use_decoder = decoder_cost < SWITCH_RATIO * state_cost
        links = decoder_links if use_decoder else state_links
        self._previous = (patches[patches[:, 7] > 0.5, :3], links)
        return from_decoder if use_decoder else from_state


def load_decoder(embodiment: Embodiment, refine: bool = True,
                 encoder: tuple[ContactEncoder, IntentReadout, str] | None = None) -> IntentDecoder:
    """The deployed decoder of ``embodiment`` (looked up by name and model fingerprint);
    ``encoder``: the result of :func:`load_encoder` if the caller has it already."""
    name = checkpoints.decoder_file(embodiment)
    path = checkpoints.find(name)
    if path is None:
        source = getattr(embodiment, "source", None)
        hint = f"kite-train decoders --embodiment-file {source}" if source else \
            f"kite-train decoders --embodiments {embodiment.name}"
        raise _missing(f"(decoder {name})", hint)
    groups, meta, digest = checkpoints.load(path)
    decoder = ActionDecoder(embodiment.joint_limits, width=int(meta.get("width", 256)))
    decoder.load_state_dict(groups["decoder"])
    _, readout, encoder_digest = encoder or load_encoder()
    if meta.get("encoder_sha256") != encoder_digest:
        raise checkpoints.CheckpointError(
            f"{path} was trained with another intent encoder than {checkpoints.find(checkpoints.ENCODER_FILE)}; "
            f"retrain it against this one: kite-train decoders --embodiments {embodiment.name} (or all decoders jointly)")
    return IntentDecoder(embodiment, decoder, readout, checkpoints.combined_digest([digest, encoder_digest]), refine)


def load_policy(task: str, source: str, encoder_digest: str | None = None, target: str | None = None,
                target_demos: int = 0) -> tuple[IntentPolicy, dict[str, Any], str]:
    """pi of (task, source), eval mode, its metadata and sha256 (with ``target_demos``:
    the one fine-tuned on that many ``target`` demonstrations). With ``encoder_digest``,
    a policy trained against another encoder is refused (its z would mean something else)."""
    path = checkpoints.find(checkpoints.policy_file(task, source, target, target_demos))
    if path is None:
        command = f"kite-train policy --task {task} --source {source}"
        if target_demos:
            command += f" --target {target} --target-demos {target_demos}"
        raise _missing(source, command, task)
    groups, meta, digest = checkpoints.load(path)
    if encoder_digest is not None and meta.get("encoder_sha256") != encoder_digest:
        raise checkpoints.CheckpointError(
            f"{path} was trained against another intent encoder; retrain it: "
            f"kite-train policy --task {task} --source {source}")
    policy = IntentPolicy(int(meta["num_features"]), anchored=bool(meta.get("anchored", False)))
    policy.load_state_dict(groups["policy"])
    return policy.eval(), meta, digest


DEFAULT_SOURCE = {"CubePick": "Gripper", "KeyboardPress": "WujiHand", "BottlePump": "WujiHand"}


def canonical_source(task: str, source: str | None) -> str:
    """The source embodiment's canonical name; ``None``: the grid's source of ``task``."""
    if source is None:
        return DEFAULT_SOURCE[task]
    return embodiments.load(source).name


@dataclass
class Deployment:
    """What an intent agent loads for one env: its task, source, E and the target's decoder."""

    task: str
    source: str
    encoder: ContactEncoder
    encoder_digest: str
    decoder: IntentDecoder


def load_deployment(env: Any, source: str | None, refine: bool) -> Deployment:
    """E and the target's decoder for ``env`` (each file read once), with the task and source."""
    base = env.unwrapped
    task = base.task.name
    loaded = load_encoder()
    return Deployment(task, canonical_source(task, source), loaded[0], loaded[2],
                      load_decoder(base.embodiment, refine=refine, encoder=loaded))
