"""Command-line options for importing a robot file, shared by ``kite-demos``,
``kite-train decoders`` and ``kite-eval``: the keyword options of
:func:`kite_envs.register_embodiment`, spelled the same way everywhere.

    group = parser.add_argument_group("robot files")
    add_robot_file_arguments(group)
    ...
    kite_envs.register_embodiment(path, name, **robot_file_options(args))
"""

from __future__ import annotations

import argparse
from typing import Any

from kite_envs.embodiments.imported import robot_options


def add_robot_file_arguments(group: argparse._ActionsContainer) -> None:
    """Add ``--root-link``, ``--package-dir``, ``--mount-rpy`` and ``--inertia-from-geometry``."""
    group.add_argument("--root-link", help="mount this link's sub-tree, drop the rest (arm + hand files)")
    group.add_argument("--package-dir", action="append", default=None, metavar="DIR",
                       help="folder searched first for package:// meshes (repeatable)")
    group.add_argument("--mount-rpy", type=float, nargs=3, metavar=("ROLL", "PITCH", "YAW"),
                       help="root link orientation in the wrist frame, radians (default: detected)")
    group.add_argument("--inertia-from-geometry", action="store_true",
                       help="recompute link inertias from the collision shapes (placeholder inertias)")


def robot_file_options(args: argparse.Namespace) -> dict[str, Any]:
    """The import options given on the command line, checked, defaults left out (``{}``:
    a plain import)."""
    return robot_options(args.root_link, args.package_dir, args.mount_rpy, args.inertia_from_geometry)


def given(args: argparse.Namespace) -> list[str]:
    """The robot-file options that were given (to refuse them where no file is)."""
    return [f"--{key.replace('_', '-')}" for key in ("root_link", "package_dir", "mount_rpy")
            if getattr(args, key) is not None] + (["--inertia-from-geometry"] if args.inertia_from_geometry else [])
