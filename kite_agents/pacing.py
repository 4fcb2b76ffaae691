"""Pacing: hold the intent while the hand is still on its way to the decoder's command.

An intent sequence runs on its own clock: pi's (it sees no hand, so its latent moves on
as the source's demonstrations did) or a replayed source episode's. On a target slower
than the source the intent then moves on before the hand has got there: CubePick
BarrettHand -> Gripper, pi closed the jaws above the cube while the hand was still coming
down, and they came to rest on its top face. :class:`HandPacing` tells an agent when to
hold its intent instead: it uses only the decoder's side - the joint state, the
decoder's last command and the target's FK.
"""

from __future__ import annotations

import numpy as np

from kite_agents.models import IntentDecoder

WAIT_MM = 40.0  # mm: the intent is held while the hand is farther than this from its command ...
WAIT_STEPS = 8  # ... for at most this many steps in a row ...
CLOSING_MM = 2.0  # ... and only while the hand comes at least this much nearer per step


class HandPacing:
    """Per step, whether an agent should hold its intent (``hold(q_t)``).

    Held while the farthest of the links serving the last step's patches is more than
    ``wait_mm`` (mm) from where the decoder's last command puts it *and* nearer than at
    the last step by :data:`CLOSING_MM` (a hand stopped by contact is not waited for),
    for at most ``wait_steps`` steps in a row. ``wait_mm=0`` never holds.
    """

    def __init__(self, decoder: IntentDecoder, wait_mm: float = WAIT_MM, wait_steps: int = WAIT_STEPS) -> None:
        self.decoder, self.wait_mm, self.wait_steps = decoder, float(wait_mm), int(wait_steps)
        self.reset()

    def reset(self) -> None:
        self._held = 0  # steps in a row the intent has been held
        self._gap: float | None = None  # mm: the last step's distance from the hand to its command

    def gap_mm(self, q_t: np.ndarray) -> float | None:
        """mm from the hand at ``q_t`` (n,) to the decoder's last command, over the links
        that serve the last step's patches (their template points); ``None`` before a
        command or without refinement."""
        command = self.decoder.last_command
        _asked, points = self.decoder.last_step
        if command is None or not len(points):
            return None
        where, _ = self.decoder.embodiment.fk(np.stack([np.asarray(q_t, dtype=np.float64), command]))
        return 1000.0 * float(np.linalg.norm(where[0, points] - where[1, points], axis=1).max())

    def hold(self, q_t: np.ndarray) -> bool:
        """Whether to give the decoder the last step's intent again. Call once per step."""
        if self.wait_mm <= 0.0:
            return False
        gap = self.gap_mm(q_t)
        closing = gap is not None and (self._gap is None or gap < self._gap - CLOSING_MM)
        self._gap = gap
        if gap is not None and gap > self.wait_mm and closing and self._held < self.wait_steps:
            self._held += 1
            return True
        self._held = 0
        return False
