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
from kite_agents.refine import (LIFT_DONE, LIFT_JUMP, LIFT_STEPS, OVER_DESCENT, PRESS_DEEPER, across_distance,
                                 holds_and_presses, hover_waypoint, leading_point, lift_height, lifted, over_the_hold,
                                 pokes_only, realise)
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
    (:func:`kite_agents.refine.assign`); :meth:`reset` forgets them. A hold-and-press is
    also solved from the configuration the last step asked for, which wins on the same
    ratio: the hand is still on its way to the grasp the search found.

    A press lets up before it moves on: when a set of presses only asks its press a key
    pitch away (more than :data:`~kite_agents.refine.LIFT_JUMP` across the normal) while
    the link that made the last press is still down on it, that link is first lifted
    :data:`~kite_agents.refine.LIFT_HEIGHT` out along the old press's normal (at most
    :data:`~kite_agents.refine.LIFT_STEPS` steps), then sent on: moved across at once, a
    fingertip still in a key dragged onto its neighbour and pressed it (KeyboardPress,
    kite Wuji -> Allegro, 8 of 12 episodes lost so). A single press asked more than that
    across from where its link is is approached from above, through waypoints
    (:func:`~kite_agents.refine.hover_waypoint`: 2 cm up, 2 cm on per step, lower as it
    nears), so the link comes down onto it instead of sweeping the keys between (pi asks
    the next key's surface as soon as it is flagged; sent there at once, the Barrett
    hand's joint-space path brought its finger down on the key it had just let up). Once
    the link is over it, a single press is asked :data:`~kite_agents.refine.PRESS_DEEPER`
    farther in than pi asks: pi's asks sit 1-4 mm into the key (its labels 6 mm), and the
    Barrett hand's broad fingertip rested on keys at 12-28 % of their travel until the
    episode's end.

    A hold-and-press whose holding link is still on the wrong side of its hold (it has to
    go round the object to get there) is asked higher, over the press
    (:func:`~kite_agents.refine.over_the_hold`), and comes down at most
    :data:`~kite_agents.refine.OVER_DESCENT` per step once the links are on their sides:
    sent straight there from the start pose, the Composite's near jaw came down through
    the pump head and pushed the bottle over.
    """

    def __init__(self, embodiment: Embodiment, decoder: ActionDecoder, readout: IntentReadout, digest: str,
                 refine: bool = True) -> None:
        self.embodiment, self.decoder, self.readout, self.digest = embodiment, decoder.eval(), readout, digest
        self.refine = refine
        self._previous: tuple[np.ndarray, np.ndarray] | None = None
        self._asked: np.ndarray | None = None  # the present patches asked at the last step routed (not lifted)
        self._lift: tuple[np.ndarray, int, int] | None = None  # (old press patch (8,), its link, steps so far)
        self._command: np.ndarray | None = None  # the configuration the last step asked for
        self._raised = 0.0  # m: how far the last step raised a hold-and-press (over_the_hold)

    def reset(self) -> None:
        """Forget the last step's contact links (call at every episode start)."""
        self._previous = None
        self._asked = None
        self._lift = None
        self._command = None
        self._raised = 0.0

    @property
    def last_step(self) -> tuple[np.ndarray, np.ndarray]:
        """What the last :meth:`decode` asked, for diagnostics: the present patches pi asked
        (P, 8), world frame, m (before any let-up, waypoint or raise of :meth:`route`), and
        the template point (index into ``embodiment.template``) that realises each of the
        patches the refinement solved for (empty before the first step, and without refinement)."""
        asked = np.zeros((0, 8)) if self._asked is None else self._asked
        points = np.zeros(0, dtype=np.int64) if self._previous is None else np.asarray(self._previous[1])
        return asked, points

    @property
    def last_command(self) -> np.ndarray | None:
        """The configuration (n,) the last :meth:`decode` returned with the refinement
        (``None`` before the first step, and without refinement)."""
        return self._command

    def route(self, q_t: np.ndarray, patches: np.ndarray) -> np.ndarray:
        """The patches (K, 8) the refinement realises this step for the asked ``patches``:
        as asked, or the last press let up, or a waypoint toward a press asked from afar
        (see the class). Call once per step, in order (it keeps the last steps' asks)."""
        present = patches[patches[:, 7] > 0.5]
        asked = self._asked
        if self._lift is not None:
            anchor, link, steps = self._lift
            returned = len(present) and across_distance(anchor[:3], present[:, :3], anchor[3:6]).min() <= LIFT_JUMP
            if (pokes_only(patches) and not returned and steps < LIFT_STEPS
                    and lift_height(self.embodiment, q_t, link, anchor[:3], anchor[3:6]) < LIFT_DONE):
                self._lift = (anchor, link, steps + 1)
                return lifted(patches, anchor)
            self._lift = None
            self._hand_on(present)
            asked = None  # let up: no second lift from the same press
        self._asked = present
        if self._previous is not None and (holds_and_presses(patches) or self._raised > 0.0):
            # A holding link on its way round to the far side of the hold goes over the
            # object; the raise comes down gradually, so the set stays the one the links
            # were chosen for (refine.covers) and the hand descends onto the hold. It comes
            # down gradually too when a step's set is no hold-and-press: pi's neck patches
            # lose their opposition for a step now and then (normals tilted up), and the
            # Composite's jaws, sent down at once, knocked the pump head.
            self._raised = max(over_the_hold(self.embodiment, q_t, patches, self._previous[1]),
                               self._raised - OVER_DESCENT)
            if self._raised > 0.0:
                out = patches.copy()
                out[patches[:, 7] > 0.5, 2] += self._raised
                return out
        if self._previous is None or not pokes_only(patches):
            return patches
        body = np.asarray(self.embodiment.template.body_ids)
        if asked is not None and pokes_only(asked) and len(asked) == len(self._previous[1]):
            for old, point in zip(asked, self._previous[1]):
                if across_distance(old[:3], present[:, :3], old[3:6]).min() <= LIFT_JUMP:
                    continue
                link = int(body[point])
                if lift_height(self.embodiment, q_t, link, old[:3], old[3:6]) < LIFT_DONE:
                    self._lift = (old.copy(), link, 1)
                    return lifted(patches, old)
        if len(present) == 1 and len(self._previous[1]) == 1:
            # One press, its link last step's: asked from afar, it is approached from above.
            link = int(body[self._previous[1][0]])
            waypoint = hover_waypoint(leading_point(self.embodiment, q_t, link, present[0, 3:6]), present[0])
            out = patches.copy()
            k = np.flatnonzero(patches[:, 7] > 0.5)[0]
            if waypoint is not None:
                # Handed on as the real ask, not the waypoint realised: the link search
                # then runs again at every step of the approach, and re-chooses the link as
                # the hand nears (handed on as the waypoint, the first choice, made from
                # afar, stays: KeyboardPress kite Wuji -> Composite 97 -> 78 % at 100 episodes).
                self._hand_on(present)
                out[k, :3] = waypoint
            else:
                out[k, :3] -= out[k, 3:6] * PRESS_DEEPER
            return out
        return patches

    def _hand_on(self, present: np.ndarray) -> None:
        """A single press moving on keeps the link that made the last one (the Composite's
        stick, lifted off one key, was otherwise re-chosen as a jaw that the stick's own
        clearance then held 11 mm above the next key)."""
        if self._previous is not None and len(present) == 1 and len(self._previous[1]) == 1:
            self._previous = (present[:, :3].copy(), self._previous[1])

    @torch.no_grad()
    def decode(self, q_t: np.ndarray, z: torch.Tensor) -> np.ndarray:
        q_t = np.asarray(q_t, dtype=np.float64)
        q = self.decoder(torch.as_tensor(q_t, dtype=torch.float32)[None], z.reshape(1, -1))[0].numpy()
        q = q.astype(np.float64)
        if not self.refine:
            return self.embodiment.clip(q)
        patches = self.route(q_t, self.readout(z.reshape(1, -1))[0].numpy())
        from_state, state_cost, state_links = realise(self.embodiment, self.embodiment.clip(q_t), patches,
                                                      previous=self._previous)
        if self._command is not None and holds_and_presses(patches):
            # A hold-and-press keeps the grasp it searched for: the hand is still on its way
            # to the last step's solution (the Composite rolled to hold a neck with its jaws
            # level, the stick above), and solved afresh from where it is, it falls back to
            # the nearer pose (unrolled, the stick 12 cm from the pump head).
            from_last, last_cost, last_links = realise(self.embodiment, self._command, patches,
                                                       previous=self._previous, pair_search=False)
            if last_cost < SWITCH_RATIO * state_cost:
                from_state, state_cost, state_links = from_last, last_cost, last_links
        from_decoder, decoder_cost, decoder_links = realise(self.embodiment, q, patches, pair_search=False)
        # Continuity first: the decoder's start (possibly another wrist turn or other fingers)
        # is taken only when it realises the intent clearly better than moving on from q_t.
        use_decoder = decoder_cost < SWITCH_RATIO * state_cost
        links = decoder_links if use_decoder else state_links
        self._previous = (patches[patches[:, 7] > 0.5, :3], links)
        self._command = from_decoder if use_decoder else from_state
        return self._command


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
    policy = IntentPolicy(int(meta["num_features"]), anchored=bool(meta.get("anchored", False)),
                          flagged_first=bool(meta.get("flagged_first", False)))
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
