"""Evaluation cells: (task, source embodiment, target embodiment) triples.

- :data:`GRID`: the paper's nine transfer settings, as data;
- :func:`matrix_cells`: every ordered pair of different built-in embodiments that can
  both do the task (both env ids registered), for every task, read from the Gymnasium
  registry at run time;
- :func:`custom_cells`: the product of given tasks, one source and given targets.

The agent is trained (or given demonstrations) on ``source`` and evaluated in the env
``KITE/<task>-<target>-v0``. Names are canonical: task names as in ``kite_envs.TASKS``,
embodiment names as in the env ids.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass
from pathlib import Path

import gymnasium as gym

import kite_envs
from kite_envs import embodiments


@dataclass(frozen=True)
class Cell:
    """One transfer setting.

    Attributes:
        task: task name (``CubePick``, ``KeyboardPress``, ``BottlePump``).
        source: embodiment the agent learnt from, or ``None`` for agents that need none.
        target: embodiment the agent is evaluated on (the env's).
        robot_file: for an imported target, the URDF/MJCF file it was registered from
            (worker processes register it again before making the env).
        robot_options: its import options (:func:`kite_envs.register_embodiment`'s
            keywords) as a JSON object with sorted keys, ``"{}"`` for a plain import.
    """

    task: str
    source: str | None
    target: str
    robot_file: str | None = None
    robot_options: str = "{}"

    def register(self) -> None:
        """Register an imported target (with its options) unless this process has its env."""
        if self.robot_file and self.env_id not in gym.registry:
            kite_envs.register_embodiment(self.robot_file, name=self.target, **json.loads(self.robot_options))

    @property
    def env_id(self) -> str:
        return f"KITE/{self.task}-{self.target}-v0"

    @property
    def key(self) -> tuple[str, str | None, str]:
        return (self.task, self.source, self.target)

    def label(self) -> str:
        """``KeyboardPress WujiHand -> AllegroHand`` (or ``KeyboardPress AllegroHand``)."""
        return f"{self.task} {self.source} -> {self.target}" if self.source else f"{self.task} {self.target}"

    def describe(self) -> dict:
        """The cell as it is written in results files and journals."""
        robot = None
        if self.robot_file:
            robot = {"path": self.robot_file, "sha256": hashlib.sha256(Path(self.robot_file).read_bytes()).hexdigest()}
            if self.robot_options != "{}":
                robot["options"] = json.loads(self.robot_options)
        return {"task": self.task, "source": self.source, "target": self.target, "env_id": self.env_id,
                "robot_file": robot}


#: The paper's nine transfer settings (task, source, target).
GRID: tuple[tuple[str, str, str], ...] = (
    ("CubePick", "Gripper", "BarrettHand"),
    ("CubePick", "Gripper", "AllegroHand"),
    ("CubePick", "Gripper", "WujiHand"),
    ("KeyboardPress", "WujiHand", "BarrettHand"),
    ("KeyboardPress", "WujiHand", "AllegroHand"),
    ("KeyboardPress", "WujiHand", "Composite"),
    ("BottlePump", "WujiHand", "BarrettHand"),
    ("BottlePump", "WujiHand", "AllegroHand"),
    ("BottlePump", "WujiHand", "Composite"),
)


def canonical_task(name: str) -> str:
    """``"cubepick"`` -> ``"CubePick"``; unknown names raise ``ValueError`` listing the valid ones."""
    lookup = {t.lower(): t for t in kite_envs.TASKS}
    if name.lower() not in lookup:
        raise ValueError(f"unknown task {name!r}; valid tasks: {', '.join(kite_envs.TASKS)}")
    return lookup[name.lower()]


def canonical_embodiment(name: str) -> str:
    """Built-in or registered name or alias, any case -> the name in env ids; unknown
    names raise ``ValueError`` listing the valid ones."""
    return embodiments.canonical_name(name)


def is_registered(task: str, embodiment: str) -> bool:
    """Whether ``KITE/<task>-<embodiment>-v0`` exists (an embodiment that cannot do a
    task has no env for it)."""
    return f"KITE/{task}-{embodiment}-v0" in gym.registry


def _require_registered(cells: list[Cell], what: str) -> list[Cell]:
    missing = []
    for cell in cells:
        ids = [cell.env_id] + ([f"KITE/{cell.task}-{cell.source}-v0"] if cell.source else [])
        missing += [i for i in ids if i not in gym.registry and i not in missing]
    if missing:
        raise LookupError(f"{what} needs env ids that are not registered: {', '.join(missing)} "
                          f"(registered KITE ids: {', '.join(kite_envs.env_ids())})")
    return cells


def grid_cells() -> list[Cell]:
    """The nine cells of :data:`GRID`.

    Raises:
        LookupError: an env id of the grid (source or target) is not registered; the
            message names it. Nothing is skipped silently.
    """
    return _require_registered([Cell(*c) for c in GRID], "--grid")


def matrix_cells(tasks: tuple[str, ...] | None = None) -> list[Cell]:
    """Every (task, source, target) with source != target among the built-in embodiments
    for which both ``KITE/<task>-<source>-v0`` and ``KITE/<task>-<target>-v0`` are
    registered, tasks in ``kite_envs.TASKS`` order."""
    names = embodiments.names()
    cells = []
    for task in tasks or tuple(kite_envs.TASKS):
        able = [n for n in names if is_registered(task, n)]
        cells += [Cell(task, s, t) for s in able for t in able if s != t]
    return cells


def custom_cells(tasks: list[str], source: str | None, targets: list[str],
                 robot_files: dict[str, str] | None = None,
                 robot_options: dict[str, dict] | None = None) -> list[Cell]:
    """Cells for every task x target with one source (names canonicalised first).

    Args:
        robot_files: target name -> robot file, for targets imported with
            ``kite_envs.register_embodiment``.
        robot_options: target name -> its import options (default: a plain import).

    Raises:
        ValueError: an unknown task or embodiment (lists the valid ones).
        LookupError: an env id is not registered (that embodiment cannot do the task).
    """
    robot_files = robot_files or {}
    tasks = [canonical_task(t) for t in tasks]
    src = canonical_embodiment(source) if source else None
    tgts = [canonical_embodiment(t) for t in targets]
    options = {name: json.dumps(opts, sort_keys=True) for name, opts in (robot_options or {}).items()}
    cells = [Cell(t, src, g, robot_files.get(g), options.get(g, "{}")) for t in tasks for g in tgts]
    return _require_registered(cells, "this evaluation")
