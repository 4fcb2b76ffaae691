"""Point clouds of the task objects from virtual depth cameras, by ray casting.

Each camera casts one ray per pixel with ``mujoco.mj_multiRay`` (no rendering, no GL).
A ray keeps its hit only if the first geom it meets belongs to a task object, so the
cloud is segmented from table and robot and the robot occludes what it covers. Hits
are resampled to a fixed N points with a generator the environment seeds from
``reset(seed=...)``, so clouds are reproducible.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from kite_envs.scene import DepthCamera


@dataclass
class PointCloud:
    """points (N, 3) float32 world frame (m); features (N, F) float32; hits before resampling."""

    points: np.ndarray
    features: np.ndarray
    hits: int


class RayCaster:
    """Casts the rays of a fixed set of cameras against a compiled scene.

    Args:
        model: the scene model.
        cameras: the virtual depth cameras.
        object_geoms: geom ids that count as task objects (kept in the cloud).
        feature_geoms: one array of geom ids per feature column; a point gets 1.0 in
            column k when its geom is in ``feature_geoms[k]``.
        num_points: N, points per cloud.
        depth_noise: standard deviation of Gaussian noise on each ray's depth (m).
        max_depth: rays longer than this miss (m).
    """

    def __init__(self, model: mujoco.MjModel, cameras: tuple[DepthCamera, ...], object_geoms: np.ndarray,
                 feature_geoms: list[np.ndarray], num_points: int = 512, depth_noise: float = 0.0,
                 max_depth: float = 2.0) -> None:
        if num_points < 1:
            raise ValueError(f"num_points must be positive, got {num_points}")
        if depth_noise < 0:
            raise ValueError(f"depth_noise must be >= 0 (m), got {depth_noise}")
        self.model = model
        self.cameras = cameras
        self.num_points = num_points
        self.depth_noise = depth_noise
        self.max_depth = max_depth
        self._origins = [np.asarray(c.position, dtype=np.float64) for c in cameras]
        self._dirs = [np.ascontiguousarray(c.ray_directions()) for c in cameras]
        total = sum(len(d) for d in self._dirs)
        self._geomid = np.empty(total, dtype=np.int32)
        self._dist = np.empty(total, dtype=np.float64)
        self._is_object = np.zeros(model.ngeom + 1, dtype=bool)  # index -1 (miss) -> last entry, False
        self._is_object[np.asarray(object_geoms, dtype=np.int64)] = True
        self.set_features(feature_geoms)
        self._all_origins = np.concatenate([np.broadcast_to(o, d.shape) for o, d in zip(self._origins, self._dirs)])
        self._all_dirs = np.concatenate(self._dirs)
        # only visible geom groups 0-2 block rays (the Shadow hand's collision shapes sit in group 4
        # under its visual meshes in group 1; both count as robot)
        self._groups = np.array([1, 1, 1, 0, 1, 0], dtype=np.uint8)

    def set_features(self, feature_geoms: list[np.ndarray]) -> None:
        """Replace the feature columns (e.g. a new target key each episode)."""
        table = np.zeros((self.model.ngeom + 1, len(feature_geoms)), dtype=np.float32)
        for k, geoms in enumerate(feature_geoms):
            table[np.asarray(geoms, dtype=np.int64), k] = 1.0
        self._feature_table = table

    @property
    def num_features(self) -> int:
        return self._feature_table.shape[1]

    def cast(self, data: mujoco.MjData) -> tuple[np.ndarray, np.ndarray]:
        """Per ray: hit geom id (-1 = miss) and distance (m)."""
        start = 0
        for origin, dirs in zip(self._origins, self._dirs):
            n = len(dirs)
            mujoco.mj_multiRay(self.model, data, origin, dirs.reshape(-1), self._groups, 1, -1,
                               self._geomid[start:start + n], self._dist[start:start + n], None, n,
                               self.max_depth)
            start += n
        return self._geomid, self._dist

    def point_cloud(self, data: mujoco.MjData, rng: np.random.Generator) -> PointCloud:
        """Object points seen by the cameras, resampled to N with ``rng``.

        With no object visible, all N points are zeros and every feature is 0.
        """
        geomid, dist = self.cast(data)
        keep = self._is_object[geomid] & (dist >= 0)
        idx = np.flatnonzero(keep)
        n = self.num_points
        if idx.size == 0:
            return PointCloud(np.zeros((n, 3), np.float32), np.zeros((n, self.num_features), np.float32), 0)
        pick = idx[rng.choice(idx.size, size=n, replace=idx.size < n)]
        depth = dist[pick]
        if self.depth_noise > 0:
            depth = depth + rng.normal(0.0, self.depth_noise, size=n)
        points = self._all_origins[pick] + self._all_dirs[pick] * depth[:, None]
        return PointCloud(points.astype(np.float32), self._feature_table[geomid[pick]], int(idx.size))
