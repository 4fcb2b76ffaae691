"""KITE suite: Gymnasium environments for zero-shot cross-embodiment manipulation.

Public entry points:

- :mod:`kite_envs.embodiments` - ``names()``, ``load(name_or_path)``: the robots;
- :func:`register_embodiment` - bring your own URDF/MJCF hand or gripper.
"""

from __future__ import annotations

from pathlib import Path

from kite_envs import embodiments
from kite_envs.embodiments import Embodiment, RobotFileError

__all__ = ["Embodiment", "RobotFileError", "embodiments", "register_embodiment"]
__version__ = "0.1.0"


def register_embodiment(path: str | Path, name: str | None = None) -> Embodiment:
    """Make a URDF or MJCF hand/gripper an embodiment of the suite.

    The robot is mounted on the floating wrist, its contact template generated, and
    it becomes loadable as ``embodiments.load(name)``.

    Args:
        path: ``.urdf``, ``.xml`` or ``.mjcf`` file; meshes must lie in its folder.
        name: letters and digits (default: from the file name, ``my_hand.urdf`` -> ``MyHand``).

    Raises:
        RobotFileError: the file is malformed, has no actuatable joints, misses or
            escapes with a mesh file, or has implausible sizes (message names file and problem).
    """
    return embodiments.register(path, name)
