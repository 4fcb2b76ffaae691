"""Press skill: press one point or a sequence of points straight down, each with its release.

The hand takes its press posture (:func:`kite_envs.experts.postures.press_posture`: one
pressing face sticks out below everything that is not right over the part), turned to
the parts' layout; the wrist translation that puts the face on a goal is exact. Per goal:
above it (5 cm for the first, :data:`HOVER` for the next), touch, push 2 mm per step to
beyond the part's travel, and - for a press-and-release - back up to the hover height
before moving on, so a part is let go before the next is pressed.
"""

from __future__ import annotations

import numpy as np

from kite_envs.embodiments.base import Embodiment
from kite_envs.experts.ik import place, turn
from kite_envs.experts.plans import Waypoint
from kite_envs.experts.postures import press_posture
from kite_envs.tasks.base import PressGoal

CLEAR_MARGIN = 0.003  # m: beyond the part's radius plus this, nothing else may be pressed
HOVER = 0.012  # m: the face's height above a part between presses
PUSH_STEP = 0.002  # m per control step
RELEASE_SETTLE = 3  # control steps at the hover height after a release: soft finger servos lag


def press_plan(embodiment: Embodiment, goals: list[PressGoal]) -> list[Waypoint]:
    """Waypoints pressing ``goals`` one after the other (a single goal is a sequence of one)."""
    plan: list[Waypoint] = []
    for index, goal in enumerate(goals):
        posture = press_posture(embodiment, round(goal.radius + CLEAR_MARGIN, 6), round(goal.travel, 6))
        q = turn(posture.q, (goal.yaw + np.pi) % (2 * np.pi) - np.pi, np.zeros(2))
        face = posture.face

        def at(height: float, q: np.ndarray = q, face: np.ndarray = face, point: np.ndarray = goal.point) -> np.ndarray:
            return place(embodiment, q, face, point + [0, 0, height])

        plan += [Waypoint(at(0.05 if index == 0 else HOVER), 2 if index == 0 else 0), Waypoint(at(0.004), 1)]
        for depth in np.arange(PUSH_STEP, goal.travel + 1e-9, PUSH_STEP):
            plan.append(Waypoint(at(-depth), 0))
        plan.append(Waypoint(at(-goal.travel), 1))
        if goal.release:
            plan.append(Waypoint(at(HOVER), RELEASE_SETTLE))
    plan[-1].settle = 1000
    return plan
