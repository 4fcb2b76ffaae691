"""Point clouds of the task objects from virtual depth cameras, by ray casting.

Each camera casts one ray per pixel with ``mujoco.mj_multiRay`` (no rendering, no GL).
A ray keeps its hit only if the first geom it meets belongs to a task object, so the
cloud is segmented from table and robot and the robot occludes what it covers. Hits
are resampled to a fixed N points with a generator the environment seeds from
``reset(seed=...)``, so clouds are reproducible.

Two shortcuts make this cheap without changing a single point (``RayCaster.cast_all``
is the brute-force reference the tests compare against):

- only rays whose direction passes through the bounding sphere of the task objects
  are cast (the others cannot hit an object), up to that sphere's far side;
- rays test only geom groups that can stand in front of an object: robot and object
  collision shapes (groups 0, 3, 4, 5). The table and floor (group 2, ``SCENE_GROUP``)
  are skipped - they are never between a camera above the table and an object on it -
  and so are visual-only meshes (group 1), whose collision shapes stand in for them.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from kite_envs.scene import SCENE_GROUP, DepthCamera

RAY_GROUPS = np.array([1, 0, 0, 1, 1, 1], dtype=np.uint8)  # geom groups that block rays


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
        cameras: the virtual depth cameras (above the table).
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
        self._object_geoms = np.asarray(object_geoms, dtype=np.int64)
        self._origins = [np.asarray(c.position, dtype=np.float64) for c in cameras]
        self._dirs = [np.ascontiguousarray(c.ray_directions()) for c in cameras]
        self._offsets = np.cumsum([0] + [len(d) for d in self._dirs])
        self._is_object = np.zeros(model.ngeom + 1, dtype=bool)  # index -1 (miss) -> last entry, False
        self._is_object[self._object_geoms] = True
        self.set_features(feature_geoms)
        self._all_origins = np.concatenate([np.broadcast_to(o, d.shape) for o, d in zip(self._origins, self._dirs)])
        self._all_dirs = np.concatenate(self._dirs)

    def set_features(self, feature_geoms: list[np.ndarray]) -> None:
        """Replace the feature columns (e.g. a new target key each episode)."""
        table = np.zeros((self.model.ngeom + 1, len(feature_geoms)), dtype=np.float32)
        for k, geoms in enumerate(feature_geoms):
            table[np.asarray(geoms, dtype=np.int64), k] = 1.0
        self._feature_table = table

    @property
    def num_features(self) -> int:
        return self._feature_table.shape[1]

    @property
    def num_rays(self) -> int:
        return int(self._offsets[-1])

    def _object_sphere(self, data: mujoco.MjData) -> tuple[np.ndarray, float]:
        centres = data.geom_xpos[self._object_geoms]
        radii = self.model.geom_rbound[self._object_geoms]
        lo, hi = (centres - radii[:, None]).min(axis=0), (centres + radii[:, None]).max(axis=0)
        centre = (lo + hi) / 2
        return centre, float((np.linalg.norm(centres - centre, axis=1) + radii).max())

    def cast(self, data: mujoco.MjData) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The rays that can reach an object: (ray index, hit geom id or -1, distance in m)."""
        centre, radius = self._object_sphere(data)
        indices, geomids, dists = [], [], []
        for k, (origin, dirs) in enumerate(zip(self._origins, self._dirs)):
            to_centre = centre - origin
            distance = float(np.sqrt(to_centre @ to_centre))
            if distance > radius:
                cos_cone = np.sqrt(1.0 - (radius / distance) ** 2)
                rays = np.flatnonzero(dirs @ (to_centre / distance) >= cos_cone - 1e-9)
            else:
                rays = np.arange(len(dirs))
            if rays.size == 0:
                continue
            geomid = np.empty(rays.size, dtype=np.int32)
            dist = np.empty(rays.size, dtype=np.float64)
            mujoco.mj_multiRay(self.model, data, origin, np.ascontiguousarray(dirs[rays]).reshape(-1), RAY_GROUPS,
                               1, -1, geomid, dist, None, rays.size, min(self.max_depth, distance + radius))
            indices.append(rays + self._offsets[k])
            geomids.append(geomid)
            dists.append(dist)
        if not indices:
            return np.zeros(0, np.int64), np.zeros(0, np.int32), np.zeros(0)
        return np.concatenate(indices), np.concatenate(geomids), np.concatenate(dists)

    def cast_all(self, data: mujoco.MjData) -> tuple[np.ndarray, np.ndarray]:
        """Brute-force reference: every ray, table and floor included, no cut-off."""
        groups = RAY_GROUPS.copy()
        groups[SCENE_GROUP] = 1
        geomid = np.empty(self.num_rays, dtype=np.int32)
        dist = np.empty(self.num_rays, dtype=np.float64)
        for k, (origin, dirs) in enumerate(zip(self._origins, self._dirs)):
            sl = slice(self._offsets[k], self._offsets[k + 1])
            mujoco.mj_multiRay(self.model, data, origin, dirs.reshape(-1), groups, 1, -1, geomid[sl], dist[sl], None,
                               len(dirs), self.max_depth)
        return geomid, dist

    def point_cloud(self, data: mujoco.MjData, rng: np.random.Generator) -> PointCloud:
        """Object points seen by the cameras, resampled to N with ``rng``.

        With no object visible, all N points are zeros and every feature is 0.
        """
        rays, geomid, dist = self.cast(data)
        hits = np.flatnonzero(self._is_object[geomid])
        n = self.num_points
        if hits.size == 0:
            return PointCloud(np.zeros((n, 3), np.float32), np.zeros((n, self.num_features), np.float32), 0)
        pick = hits[rng.choice(hits.size, size=n, replace=hits.size < n)]
        depth = dist[pick]
        if self.depth_noise > 0:
            depth = depth + rng.normal(0.0, self.depth_noise, size=n)
        ray = rays[pick]
        points = self._all_origins[ray] + self._all_dirs[ray] * depth[:, None]
        return PointCloud(points.astype(np.float32), self._feature_table[geomid[pick]], int(hits.size))
