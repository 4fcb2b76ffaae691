"""Tasks of the suite, one per file: CubePick, KeyboardPress, BottlePump."""

from __future__ import annotations

from kite_envs.tasks.base import GraspGoal, PressGoal, Task, TaskStatus
from kite_envs.tasks.bottle_pump import BottlePump
from kite_envs.tasks.cube_pick import CubePick
from kite_envs.tasks.keyboard_press import KeyboardPress

TASKS: dict[str, type[Task]] = {"CubePick": CubePick, "KeyboardPress": KeyboardPress, "BottlePump": BottlePump}

__all__ = ["TASKS", "Task", "TaskStatus", "GraspGoal", "PressGoal", "CubePick", "KeyboardPress", "BottlePump"]


def make_task(name: str) -> Task:
    """A fresh task by name; unknown names list the valid ones."""
    if name not in TASKS:
        raise ValueError(f"unknown task {name!r}; valid tasks: {', '.join(TASKS)}")
    return TASKS[name]()
