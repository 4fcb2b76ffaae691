"""KITE suite: Gymnasium environments for zero-shot cross-embodiment manipulation.

Public entry points:

- ``gym.make("KITE/<Task>-<Embodiment>-v0")`` - the 15 environments (registered on import);
- :mod:`kite_envs.embodiments` - ``names()``, ``load(name_or_path)``: the robots;
- :func:`register_embodiment` - bring your own URDF/MJCF hand or gripper;
- :func:`env_ids` - every registered KITE id.
"""

from __future__ import annotations

from pathlib import Path
from typing import Iterable, Sequence

from kite_envs import embodiments
from kite_envs.embodiments import Embodiment, RobotFileError
from kite_envs.registration import _install_unknown_id_message, env_ids, register_embodiment_envs
from kite_envs.tasks import TASKS

__all__ = ["Embodiment", "RobotFileError", "TASKS", "embodiments", "env_ids", "make_expert", "register_embodiment"]
__version__ = "0.2.0"


def register_embodiment(path: str | Path, name: str | None = None, *, root_link: str | None = None,
                        package_dirs: Iterable[str | Path] | None = None, mount_rpy: Sequence[float] | None = None,
                        inertia_from_geometry: bool = False) -> Embodiment:
    """Make a URDF or MJCF hand/gripper an embodiment of the suite.

    The robot is mounted on the floating wrist with its fingers pointing down, its
    contact template generated, it becomes loadable as ``embodiments.load(name)``, and
    ``KITE/<Task>-<name>-v0`` is registered for every task (the ids carry the options,
    so vector envs in other processes rebuild the same robot).

    Args:
        path: ``.urdf``, ``.xml`` or ``.mjcf`` file. Meshes: relative to its folder
            (symlinks inside it are followed) or ``package://`` paths.
        name: letters and digits (default: from the file name, ``my_hand.urdf`` -> ``MyHand``).
        root_link: mount this link and its sub-tree, drop the rest (an arm + hand file:
            the hand's base link).
        package_dirs: folders searched first for ``package://<pkg>/...`` paths (each
            holding package folders or being one); then the file's folder and its ancestors.
        mount_rpy: (roll, pitch, yaw) in radians, URDF-style fixed axes: the root link's
            orientation in the wrist frame (= world frame at zero wrist rotation).
            Default: detected from the file so the fingers point down (world -z);
            ``robot.mount`` says what was chosen, and it is logged.
        inertia_from_geometry: recompute each link's inertia from its collision shapes,
            keeping the file's masses (files with placeholder inertias).

    Raises:
        RobotFileError: the file is malformed, has no actuatable joints, misses or
            escapes with a mesh file, names an unknown package or link, or is
            implausible: sizes, reach from the wrist (an arm: pass ``root_link``),
            inertias, mass, no moving distal link (the message names file and problem).
    """
    robot = embodiments.register(path, name, root_link=root_link, package_dirs=package_dirs, mount_rpy=mount_rpy,
                                 inertia_from_geometry=inertia_from_geometry)
    register_embodiment_envs(robot.name, robot_file=str(robot.source), robot_options=robot.robot_options)
    return robot


for _name in embodiments.names():
    register_embodiment_envs(_name)
_install_unknown_id_message()


def make_expert(env, strict: bool = False, plan_cache: bool = True):
    """The privileged scripted expert for a KITE env (see :mod:`kite_envs.experts`).

    ``strict`` raises ``kite_envs.experts.PlanningError`` instead of warning when no
    planned candidate succeeds in the expert's sandbox; ``plan_cache=False`` plans afresh
    without reading or writing the on-disk plan cache."""
    from kite_envs.experts import make_expert as _make_expert

    return _make_expert(env, strict=strict, plan_cache=plan_cache)
