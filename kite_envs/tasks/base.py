"""The task interface: scene objects, per-episode randomisation, success, reward, plan.

A task adds its objects to the scene spec (names start with ``obj/``), then, bound to
the compiled model, randomises them from the episode's generator and judges the
simulated state. It never touches the robot: objects move only through contact.

Units: metres, radians, seconds; world frame (origin at the table-top centre, z up);
quaternions (w, x, y, z).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import mujoco
import numpy as np

from kite_envs.contacts import ContactSet
from kite_envs.embodiments.base import Embodiment

OBJ = "obj/"


@dataclass
class TaskStatus:
    """What a task makes of the current simulated state.

    Attributes:
        success: the success condition holds (see each task's docstring).
        failure: an unrecoverable state (object off the table, bottle tipped...).
        failure_reason: a few words when ``failure``.
        dense_reward: shaped reward in [0, 1] (see each task's docstring).
        state: privileged task state for ``info`` (arrays and floats).
    """

    success: bool
    failure: bool
    dense_reward: float
    state: dict[str, Any]
    failure_reason: str = ""


@dataclass(frozen=True)
class GraspGoal:
    """Expert plan: grasp a box-like object and lift it.

    centre (3,) m world; half_extents (3,) m in the object frame; yaw (rad) of the
    object about world z; lift (m) above the resting height.
    """

    centre: np.ndarray
    half_extents: np.ndarray
    yaw: float
    lift: float


@dataclass(frozen=True)
class PressGoal:
    """Expert plan: press a point straight down (world -z).

    point (3,) m on top of the part to press; radius (m) of the part's top;
    travel (m) to push beyond the rest position; yaw (rad) of the part's layout;
    release: let the part back up after the press (a press-and-release stroke).
    Neighbouring parts are kept clear by the expert's press posture (its pressing face
    sticks out below everything else), so they need not be listed.
    """

    point: np.ndarray
    radius: float
    travel: float
    yaw: float
    release: bool = False


@dataclass(frozen=True)
class HoldGoal:
    """Expert plan: hold an upright cylinder from opposite sides (the pads may slide along it).

    centre (3,) m world, the middle of the section to hold; radius and half_height (m) of
    that section.
    """

    centre: np.ndarray
    radius: float
    half_height: float


@dataclass(frozen=True)
class KeepOut:
    """A part of the object the expert's hand must not enter: an upright cylinder.

    centre (3,) m world; radius and half_height (m).
    """

    centre: np.ndarray
    radius: float
    half_height: float


@dataclass(frozen=True)
class HoldAndPress:
    """Expert plan: take the hold, then run the press (with its release) while holding.

    yaw (rad): the object's heading about its upright axis (the plan turns with it);
    keep_out: the object's other parts (cylinders), which only the hold and the press
    may touch.
    """

    hold: HoldGoal
    press: PressGoal
    yaw: float = 0.0
    keep_out: tuple[KeepOut, ...] = ()


Goal = GraspGoal | PressGoal | HoldAndPress


class Task:
    """Base class; see :class:`~kite_envs.tasks.cube_pick.CubePick` for a complete example."""

    #: Env-id name, e.g. "CubePick".
    name: str = ""
    #: Control steps per episode (20 Hz).
    horizon: int = 100
    #: Names of the point-feature columns after the first ("relevant" parts), one per column.
    feature_names: tuple[str, ...] = ()
    #: Bumped by the task whenever ``feature_geoms`` changes, so the env re-reads it.
    feature_revision: int = 0

    def refusal(self, embodiment: Embodiment) -> str:
        """Why ``embodiment`` cannot do this task in principle ("" when it can). Ids of
        refused pairs are not registered; ``gym.make`` of one raises with this reason."""
        return ""

    # -- building ------------------------------------------------------------------
    def build(self, scene: mujoco.MjSpec) -> None:
        """Add the task's bodies to ``scene`` (called once per env)."""
        raise NotImplementedError

    def bind(self, model: mujoco.MjModel) -> None:
        """Look up ids in the compiled scene (called once after compilation)."""
        raise NotImplementedError

    def object_geoms(self, model: mujoco.MjModel) -> np.ndarray:
        """All geoms of the task's bodies: what the cameras see and contacts are taken on."""
        return np.array([g for g in range(model.ngeom)
                         if model.body(model.geom_bodyid[g]).name.startswith(OBJ)], dtype=np.int64)

    def feature_geoms(self, model: mujoco.MjModel) -> list[np.ndarray]:
        """One geom-id array per column of ``point_features``."""
        return []

    # -- episodes ------------------------------------------------------------------
    def reset(self, model: mujoco.MjModel, data: mujoco.MjData, rng: np.random.Generator) -> None:
        """Randomise the objects for a new episode (data is freshly reset; forward follows)."""
        raise NotImplementedError

    def evaluate(self, model: mujoco.MjModel, data: mujoco.MjData, contacts: ContactSet,
                 robot_bodies: np.ndarray) -> TaskStatus:
        """Judge the current state; called once per control step, in order."""
        raise NotImplementedError

    def expert_goals(self, model: mujoco.MjModel, data: mujoco.MjData) -> list[Goal]:
        """Privileged plan for the scripted expert (current episode): goals done one after the other."""
        raise NotImplementedError

    def object_centre(self, data: mujoco.MjData) -> np.ndarray:
        """(3,) world position (m) of the task's main object (privileged; for heuristics and floors)."""
        raise NotImplementedError

    def progress(self) -> int:
        """Stages of the episode completed so far, as of the last :meth:`evaluate` (privileged;
        0 for a task of one stage). A replayed demonstration can wait for a slower robot
        at each stage's end (the ``oracle`` agent)."""
        return 0


def reach(data: mujoco.MjData, bodies: np.ndarray, point: np.ndarray, scale: float = 0.05) -> float:
    """exp(-d / scale), d = distance (m) from ``point`` to the nearest origin of ``bodies``."""
    offsets = data.xpos[bodies] - point
    return math.exp(-math.sqrt(float((offsets * offsets).sum(axis=1).min())) / scale)


def off_table(pos: np.ndarray, table_half: tuple[float, ...], floor: float) -> bool:
    """True when ``pos`` (world, m) is beyond the table's edge or below ``floor``."""
    return abs(pos[0]) > table_half[0] or abs(pos[1]) > table_half[1] or pos[2] < floor


def body_z_axis(data: mujoco.MjData, body: int) -> np.ndarray:
    """World direction of a body's z axis."""
    return data.xmat[body].reshape(3, 3)[:, 2].copy()


def yaw_quat(yaw: float) -> np.ndarray:
    """Quaternion (w, x, y, z) of a rotation by ``yaw`` about world z."""
    return np.array([np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)])
