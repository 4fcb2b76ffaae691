"""Contact-set ground truth: where the robot touches the task objects.

From MuJoCo's active contacts, keep those between a robot geom and a task-object geom
and express each on the object's surface: position on the object surface (world frame,
m) and the object's outward unit normal there. MuJoCo's contact normal points from
geom1 to geom2 and its position is midway between the two surfaces, ``dist`` apart
(negative when penetrating), so the object's surface point is ``pos - dist/2 * n_out``.
Vectorised over contacts.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np


@dataclass
class ContactSet:
    """K robot-object contacts.

    Attributes:
        points: (K, 3) on the object's surface, world frame, m.
        normals: (K, 3) unit, pointing out of the object.
        robot_bodies: (K,) body ids (scene model) of the touching robot links.
        object_geoms: (K,) object geom ids.
    """

    points: np.ndarray
    normals: np.ndarray
    robot_bodies: np.ndarray
    object_geoms: np.ndarray

    def __len__(self) -> int:
        return int(self.points.shape[0])


class ContactExtractor:
    """Filters a scene's contacts to robot-vs-object pairs.

    Args:
        model: scene model.
        robot_geoms: geom ids belonging to the robot.
        object_geoms: geom ids belonging to the task objects.
    """

    def __init__(self, model: mujoco.MjModel, robot_geoms: np.ndarray, object_geoms: np.ndarray) -> None:
        self._is_robot = np.zeros(model.ngeom, dtype=bool)
        self._is_robot[np.asarray(robot_geoms, dtype=np.int64)] = True
        self._is_object = np.zeros(model.ngeom, dtype=bool)
        self._is_object[np.asarray(object_geoms, dtype=np.int64)] = True
        self._geom_body = model.geom_bodyid.copy()

    def extract(self, data: mujoco.MjData) -> ContactSet:
        n = data.ncon
        if n == 0:
            return _empty()
        con = data.contact
        g1, g2 = con.geom1[:n], con.geom2[:n]
        object_first = self._is_object[g1] & self._is_robot[g2]
        object_second = self._is_robot[g1] & self._is_object[g2]
        keep = (object_first | object_second) & (con.exclude[:n] == 0)
        if not keep.any():
            return _empty()
        normal = con.frame[:n, :3][keep]
        sign = np.where(object_first[keep], 1.0, -1.0)[:, None]  # n points geom1 -> geom2
        n_out = normal * sign
        points = con.pos[:n][keep] - 0.5 * con.dist[:n][keep][:, None] * n_out
        robot_geom = np.where(object_first[keep], g2[keep], g1[keep])
        object_geom = np.where(object_first[keep], g1[keep], g2[keep])
        return ContactSet(points, n_out, self._geom_body[robot_geom], object_geom)


def _empty() -> ContactSet:
    return ContactSet(np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64))
