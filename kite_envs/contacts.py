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
        near: the robot-object pairs that are not touching but within the object geom's
            ``gap`` (MuJoCo reports them without any force; a task that gives a geom a
            margin and an equal gap uses them to tell a touch from a near-touch), or None.
    """

    points: np.ndarray
    normals: np.ndarray
    robot_bodies: np.ndarray
    object_geoms: np.ndarray
    near: "ContactSet | None" = None

    def __len__(self) -> int:
        return int(self.points.shape[0])

    def with_near(self) -> "ContactSet":
        """The contacts and their near-touches as one set (what a task with a touch gap
        counts as touching; BottlePump's hold). ``self`` when there are none."""
        near = self.near
        if near is None or len(near) == 0:
            return self
        return ContactSet(np.concatenate([self.points, near.points]), np.concatenate([self.normals, near.normals]),
                          np.concatenate([self.robot_bodies, near.robot_bodies]),
                          np.concatenate([self.object_geoms, near.object_geoms]))


class ContactExtractor:
    """Filters a scene's contacts to robot-vs-object pairs.

    Args:
        model: scene model.
        robot_geoms: geom ids belonging to the robot.
        object_geoms: geom ids belonging to the task objects.
    """

    def __init__(self, model: mujoco.MjModel, robot_geoms: np.ndarray, object_geoms: np.ndarray) -> None:
        # geom class: 0 other, 1 object, 2 robot; a pair's code is 3 * class(geom1) + class(geom2)
        self._geom_class = np.zeros(model.ngeom, dtype=np.int8)
        self._geom_class[np.asarray(object_geoms, dtype=np.int64)] = 1
        self._geom_class[np.asarray(robot_geoms, dtype=np.int64)] = 2
        self._geom_body = model.geom_bodyid.copy()

    def extract(self, data: mujoco.MjData) -> ContactSet:
        n = data.ncon
        if n == 0:
            return _empty()
        con = data.contact
        geom = con.geom[:n]
        code = 3 * self._geom_class[geom[:, 0]] + self._geom_class[geom[:, 1]]
        pairs = (code == _OBJECT_ROBOT) | (code == _ROBOT_OBJECT)
        exclude = con.exclude[:n]
        active = self._select(con, geom, code, np.flatnonzero(pairs & (exclude == 0)))
        gap = np.flatnonzero(pairs & (exclude == 1))
        if gap.size:
            active.near = self._select(con, geom, code, gap)
        return active

    def _select(self, con, geom: np.ndarray, code: np.ndarray, keep: np.ndarray) -> ContactSet:
        if keep.size == 0:
            return _empty()
        object_first = code[keep] == _OBJECT_ROBOT
        n_out = con.frame[keep, :3] * np.where(object_first, 1.0, -1.0)[:, None]  # n points geom1 -> geom2
        points = con.pos[keep] - (0.5 * con.dist[keep])[:, None] * n_out
        pair = geom[keep]
        robot_geom = np.where(object_first, pair[:, 1], pair[:, 0])
        object_geom = np.where(object_first, pair[:, 0], pair[:, 1])
        return ContactSet(points, n_out, self._geom_body[robot_geom], object_geom)


_OBJECT_ROBOT, _ROBOT_OBJECT = 3 * 1 + 2, 3 * 2 + 1


def _empty() -> ContactSet:
    return ContactSet(np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64))
