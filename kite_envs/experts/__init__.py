"""Privileged scripted experts: one mechanism for every (task, embodiment).

The expert knows nothing robot-specific beyond the ``Embodiment`` description (joint
limits, template points, batched FK), so it also drives robots imported from URDF/MJCF.
Tasks describe *what* to touch with contact goals, done one after the other
(:meth:`Task.expert_goals`); the expert turns each into joint-target waypoints with a skill:

- :class:`~kite_envs.tasks.base.PressGoal` -> :mod:`~kite_envs.experts.press` (a press
  posture; a sequence of presses, each released before the next);
- :class:`~kite_envs.tasks.base.GraspGoal` -> :mod:`~kite_envs.experts.grasp` (a pinch
  between two distal links, else a tripod of three, verified in a sandbox, then lift);
- :class:`~kite_envs.tasks.base.HoldAndPress` -> :mod:`~kite_envs.experts.hold_press`
  (two distal links hold a cylinder while a third presses and releases, verified; the
  hold keeps one heading in the world within the turns about the cylinder that the
  sandbox found clear, instead of turning with the object's heading).

Verified solutions are cached per robot, task and shape, in the process and on disk
(:mod:`~kite_envs.experts.plans`). Waypoints are held for as many steps as the env's rate
limit needs to reach them, plus a settle time. Units: metres, radians, world frame.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

from kite_envs.embodiments.base import Embodiment
from kite_envs.experts.grasp import PinchGrasp, grasp_candidates, grasp_plan, sandbox_grasp_plan
from kite_envs.experts.hold_press import (TURN_SEEDS, ClearTurns, HoldPress, canonical_shape, clear_turns,
                                          hold_press_plan, hold_press_search, sandbox_hold_press_plan,
                                          steady_turn)
from kite_envs.experts.plans import (PLANNING_SEED, SANDBOX_SEEDS, PlanningError, PlanningWarning, Waypoint,
                                     clear_plan_caches, measured, target_at, timed, verified)
from kite_envs.experts.postures import hand_postures, press_posture
from kite_envs.experts.press import press_plan
from kite_envs.tasks.base import GraspGoal, HoldAndPress, PressGoal

__all__ = ["ScriptedExpert", "make_expert", "PLANNING_SEED", "PlanningError", "PlanningWarning",
           "clear_plan_caches", "hand_postures", "press_posture"]


class ScriptedExpert:
    """Privileged scripted policy for a ``KiteEnv`` (any task, any embodiment).

    Call :meth:`reset` right after ``env.reset``; then :meth:`act` once per step.
    It reads the task's contact goals from the simulator (privileged), never the
    observation, and returns absolute joint targets in the action order.

    Args:
        env: a ``KiteEnv``, wrapped or not.
        strict: raise :class:`PlanningError` (instead of warning) when no candidate of a
            skill succeeds in the planning sandbox.
        plan_cache: reuse and store verified plans on disk (see :mod:`kite_envs.experts.plans`).
    """

    def __init__(self, env: gym.Env, strict: bool = False, plan_cache: bool = True) -> None:
        self.env = env.unwrapped
        self.embodiment: Embodiment = self.env.embodiment
        self.strict = strict
        self.plan_cache = plan_cache
        self._plan: list[tuple[np.ndarray, int]] = []
        self._step = 0

    def reset(self, seed: int | None = None) -> None:
        """Plan the episode from the current (just reset) simulator state. ``seed`` is
        accepted for API symmetry; the expert is deterministic."""
        del seed
        env = self.env
        goals = env.task.expert_goals(env.model, env.data)
        waypoints: list[Waypoint] = []
        presses: list[PressGoal] = []
        for goal in goals + [None]:
            if isinstance(goal, PressGoal):
                presses.append(goal)  # consecutive presses form one sequence
                continue
            if presses:
                waypoints += press_plan(self.embodiment, presses)
                presses = []
            if goal is None:
                break
            if isinstance(goal, GraspGoal):
                half = tuple(float(h) for h in goal.half_extents)
                grasp = verified(env, "pinch", half, PinchGrasp, lambda: grasp_candidates(self.embodiment, half),
                                 sandbox_grasp_plan, use_disk=self.plan_cache, strict=self.strict)
                waypoints += grasp_plan(self.embodiment, goal, grasp)
            elif isinstance(goal, HoldAndPress):
                shape = canonical_shape(goal)
                hold = verified(env, "hold_press", shape.key(), HoldPress,
                                lambda: hold_press_search(self.embodiment, shape), sandbox_hold_press_plan,
                                use_disk=self.plan_cache, strict=self.strict)
                # the turns about the bottle this hold tolerates, so it keeps one heading where it may
                turns = measured(env, "hold_turns", shape.key() + tuple(np.round(hold.squeeze, 9)), ClearTurns,
                                 lambda sandbox: clear_turns(sandbox, hold, SANDBOX_SEEDS[:TURN_SEEDS]),
                                 use_disk=self.plan_cache)
                waypoints += hold_press_plan(self.embodiment, goal, hold, steady_turn(goal.yaw, turns.sectors))
            else:
                raise TypeError(f"no expert skill for goal {type(goal).__name__}")
        self._plan = timed(waypoints, env.target, env.max_delta)
        self._step = 0

    def act(self, observation: Any = None) -> np.ndarray:
        """Joint targets for the current step (the observation is not needed)."""
        if not self._plan:
            raise RuntimeError("call expert.reset() after env.reset() before act()")
        q = target_at(self._plan, self._step)
        self._step += 1
        return self.embodiment.clip(q).astype(np.float32)


def make_expert(env: gym.Env, strict: bool = False, plan_cache: bool = True) -> ScriptedExpert:
    """The scripted expert for ``env`` (a ``KiteEnv``, wrapped or not); see :class:`ScriptedExpert`."""
    return ScriptedExpert(env, strict=strict, plan_cache=plan_cache)
