"""KITE suite: Gymnasium environments for zero-shot cross-embodiment manipulation.

Public entry points:

- ``gym.make("KITE/<Task>-<Embodiment>-v0")`` - the 15 environments (registered on import);
- :mod:`kite_envs.embodiments` - ``names()``, ``load(name_or_path)``: the robots;
- :func:`register_embodiment` - bring your own URDF/MJCF hand or gripper;
- :func:`env_ids` - every registered KITE id.
"""

from __future__ import annotations

from pathlib import Path

from kite_envs import embodiments
from kite_envs.embodiments import Embodiment, RobotFileError
from kite_envs.registration import _install_unknown_id_message, env_ids, register_embodiment_envs
from kite_envs.tasks import TASKS

__all__ = ["Embodiment", "RobotFileError", "TASKS", "embodiments", "env_ids", "make_expert", "register_embodiment"]
__version__ = "0.1.0"


def register_embodiment(path: str | Path, name: str | None = None) -> Embodiment:
    """Make a URDF or MJCF hand/gripper an embodiment of the suite.

    The robot is mounted on the floating wrist, its contact template generated, it
    becomes loadable as ``embodiments.load(name)``, and ``KITE/<Task>-<name>-v0`` is
    registered for every task.

    Args:
        path: ``.urdf``, ``.xml`` or ``.mjcf`` file; meshes must lie in its folder.
        name: letters and digits (default: from the file name, ``my_hand.urdf`` -> ``MyHand``).

    Raises:
        RobotFileError: the file is malformed, has no actuatable joints, misses or
            escapes with a mesh file, or has implausible sizes (message names file and problem).
    """
    robot = embodiments.register(path, name)
    register_embodiment_envs(robot.name, robot_file=str(robot.source))
    return robot


for _name in embodiments.names():
    register_embodiment_envs(_name)
_install_unknown_id_message()


def make_expert(env):
    """The privileged scripted expert for a KITE env (see :mod:`kite_envs.experts`)."""
    from kite_envs.experts import make_expert as _make_expert

    return _make_expert(env)
