"""Point clouds of the task objects from virtual depth cameras, by ray casting.

Each camera casts one ray per pixel with ``mujoco.mj_multiRay`` (no rendering, no GL).
A ray keeps its hit only if the first geom it meets belongs to a task object, so the
cloud is segmented from table and robot and the robot occludes what it covers. Hits
are resampled to a fixed N points with a generator the environment seeds from
``reset(seed=...)``, so clouds are reproducible.

Two shortcuts make this cheap without changing a single hit (``RayCaster.cast_all``
is the brute-force reference the tests compare against):

- each camera casts only the pixels of the image rectangle that bounds the projected
  corners of the object geoms' bounding boxes (the projection of a box in front of a
  camera lies in the hull of its projected corners, so no other ray can hit an
  object), and only up to the farthest corner;
- rays test only geom groups that can stand in front of an object: robot and object
  collision shapes (groups 0, 3, 4, 5). The table and floor (group 2, ``SCENE_GROUP``)
  are skipped - they are never between a camera above the table and an object on it -
  and so are visual-only meshes (group 1), whose collision shapes stand in for them.

The rays are cast against a :class:`RayScene`: copies of just those geoms, all in one
body of a separate small model, posed from the scene's data each step. ``mj_multiRay``
tests every ray against a bounding sphere of every body before it looks at that body's
geoms; with one body instead of a robot's links it runs 15-45 % fewer instructions (most
on the hands: ``scripts/count_instructions.py``), and finds the same hits at the same
distances, bit for bit (the copies have the scene geoms' types, sizes and poses). A
robot with mesh collision shapes is cast against the scene itself, because MuJoCo's
compiler re-centres a mesh it is given again, so a copy would not be bit-exact.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import mujoco
import numpy as np

from kite_envs.scene import SCENE_GROUP, DepthCamera

RAY_GROUPS = np.array([1, 0, 0, 1, 1, 1], dtype=np.uint8)  # geom groups that block rays
# geom types that a copy reproduces from type and size alone
_COPYABLE_TYPES = [int(t) for t in (mujoco.mjtGeom.mjGEOM_SPHERE, mujoco.mjtGeom.mjGEOM_CAPSULE,
                                    mujoco.mjtGeom.mjGEOM_ELLIPSOID, mujoco.mjtGeom.mjGEOM_CYLINDER,
                                    mujoco.mjtGeom.mjGEOM_BOX)]
_BOX_CORNERS = np.array([[i, j, k] for i in (0, 1) for j in (0, 1) for k in (0, 1)], dtype=np.float64)


class RayScene:
    """What ``mj_multiRay`` is called on: the ray-blocking geoms of a scene.

    Normally a separate model whose one body holds a copy of every geom in
    ``RAY_GROUPS`` (same type, size and pose; visible, group 0), plus two invisible
    geoms that stretch the body's bounding volume over every ray origin, so its
    per-body test never rejects a ray. Ray-scene geom ids map back to scene geom ids
    through :attr:`scene_geom` (index -1, a miss, maps to ``model.ngeom``). When a
    blocking geom is a mesh (or a height field or SDF), the ray scene is the scene
    model itself. Built once, from the compiled model: later edits of the scene model's
    geom sizes, groups or colours do not reach the copies (only poses are copied per step).

    Args:
        model: the scene model.
        reach: every ray origin lies within this distance of the world origin (m).
    """

    def __init__(self, model: mujoco.MjModel, reach: float) -> None:
        groups = np.clip(model.geom_group, 0, len(RAY_GROUPS) - 1)
        alpha = model.geom_rgba[:, 3].copy()  # mj_ray skips geoms drawn fully transparent
        has_material = model.geom_matid >= 0
        alpha[has_material] = model.mat_rgba[model.geom_matid[has_material], 3]
        self.blocking = np.flatnonzero(RAY_GROUPS[groups].astype(bool) & (alpha > 0))
        if not np.isin(model.geom_type[self.blocking], _COPYABLE_TYPES).all():  # meshes, height fields, SDFs
            self.model, self.data, self.groups = model, None, RAY_GROUPS
            self.scene_geom = np.arange(model.ngeom + 1)
            return
        spec = mujoco.MjSpec()
        # One body fixed to the world, its geoms left colliding: MuJoCo gives bounding volumes
        # only to colliding geoms outside the world body, and without one mj_multiRay skips its
        # angular test and intersects every geom exactly. (This model is never stepped.)
        body = spec.worldbody.add_body(name="ray_blockers", mass=1.0, ipos=[0, 0, 0], inertia=[1, 1, 1],
                                       explicitinertial=True)
        for g in self.blocking:
            body.add_geom(type=mujoco.mjtGeom(model.geom_type[g]), size=model.geom_size[g].copy(), rgba=[1, 1, 1, 1])
        for corner in (-1.0, 1.0):  # invisible (mj_ray skips alpha 0): only the bounding volume sees them
            body.add_geom(type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[1e-3, 0, 0], pos=[corner * reach] * 3,
                          rgba=[0, 0, 0, 0])
        self.model = spec.compile()
        self.data = mujoco.MjData(self.model)
        self.groups = None
        self.scene_geom = np.append(self.blocking, [model.ngeom] * 3)  # two extent geoms and a miss -> ngeom
        self._xpos = self.data.geom_xpos[:len(self.blocking)]
        self._xmat = self.data.geom_xmat[:len(self.blocking)]

    def pose(self, data: mujoco.MjData) -> mujoco.MjData:
        """Poses the copies like the scene's geoms in ``data``; returns the data to cast against."""
        if self.data is None:
            return data
        np.take(data.geom_xpos, self.blocking, axis=0, out=self._xpos)
        np.take(data.geom_xmat, self.blocking, axis=0, out=self._xmat)
        return self.data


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

    Attributes:
        rays: the :class:`RayScene` the rays are cast against.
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
        aabb = model.geom_aabb[self._object_geoms]  # (G, 6): centre, half sizes; geom frame, m
        self._local_corners = aabb[:, None, :3] + aabb[:, None, 3:] * (2 * _BOX_CORNERS - 1)  # (G, 8, 3)
        self._origins = [np.asarray(c.position, dtype=np.float64) for c in cameras]
        self._dirs = [np.ascontiguousarray(c.ray_directions()) for c in cameras]
        self._offsets = np.cumsum([0] + [len(d) for d in self._dirs])
        self._grids = [d.reshape(c.height, c.width, 3) for c, d in zip(cameras, self._dirs)]
        self._index_grids = [np.arange(self._offsets[k], self._offsets[k + 1]).reshape(c.height, c.width)
                             for k, c in enumerate(cameras)]  # global ray index of each pixel
        # One product maps world points into every camera's frame. Rows: every camera's forward
        # vector, then every right vector, then every up vector (3C, 3); minus the origins
        # expressed in those frames.
        frames = np.stack([c.frame() for c in cameras])  # (C, 3, 3): right, up, forward rows
        self._frames = np.ascontiguousarray(frames[:, [2, 0, 1]].transpose(1, 0, 2).reshape(-1, 3))
        self._origins_in_frames = np.einsum("kcj,cj->kc", self._frames.reshape(3, -1, 3),
                                            np.stack(self._origins))[..., None]  # (3, C, 1)
        self._pixel_params = [(c.width, c.height, *c.half_extent()) for c in cameras]
        # per step: depth, x and y tangents, squared distance of every object corner, per camera
        self._corner_buf = np.empty((4, len(cameras), 8 * len(self._object_geoms)))
        self._last_rects: list[tuple | None] = [None] * len(cameras)  # (rectangle, dirs, rays) cast last
        self._is_object = np.zeros(model.ngeom + 1, dtype=bool)  # by scene geom id; -1 (miss) -> last, False
        self._is_object[self._object_geoms] = True
        self.rays = RayScene(model, reach=max(float(np.linalg.norm(o)) for o in self._origins) + 1.0)
        self._ray_is_object = self._is_object[self.rays.scene_geom]  # the same, by ray-scene geom id
        self.set_features(feature_geoms)
        # (C order matters: concatenating broadcast views gives Fortran order, which np.take copies per call)
        self._all_origins = np.ascontiguousarray(
            np.concatenate([np.broadcast_to(o, d.shape) for o, d in zip(self._origins, self._dirs)]))
        self._all_dirs = np.ascontiguousarray(np.concatenate(self._dirs))
        # Output buffers: each camera's mj_multiRay writes into a contiguous slice.
        self._ray_buf = np.empty(self.num_rays, dtype=np.int64)
        self._geomid_buf = np.empty(self.num_rays, dtype=np.int32)
        self._dist_buf = np.empty(self.num_rays, dtype=np.float64)

    def set_features(self, feature_geoms: list[np.ndarray]) -> None:
        """Replace the feature columns (e.g. a new target key each episode)."""
        table = np.zeros((self.model.ngeom + 1, len(feature_geoms)), dtype=np.float32)
        for k, geoms in enumerate(feature_geoms):
            table[np.asarray(geoms, dtype=np.int64), k] = 1.0
        self._feature_table = table[self.rays.scene_geom]  # rows by ray-scene geom id

    @property
    def num_features(self) -> int:
        return self._feature_table.shape[1]

    @property
    def num_rays(self) -> int:
        return int(self._offsets[-1])

    def _object_corners(self, data: mujoco.MjData) -> np.ndarray:
        """(G * 8, 3) corners of every object geom's bounding box (``geom_aabb``, in the
        geom's frame) at its current pose, world frame, m."""
        rot = data.geom_xmat[self._object_geoms].reshape(-1, 3, 3)
        corners = data.geom_xpos[self._object_geoms][:, None] + self._local_corners @ rot.transpose(0, 2, 1)
        return corners.reshape(-1, 3)

    def ray_plan(self, data: mujoco.MjData) -> list[tuple[int, np.ndarray, np.ndarray, float]]:
        """What the sensor casts in this state (see the module docstring): per camera with
        rays, (camera index, flat ray directions (3 * R,), global ray indices (R,), cut-off m)."""
        buf = self._corner_buf  # (4, C, P); rows 0-2 first hold forward, right, up coordinates
        coords = buf[:3]
        np.matmul(self._frames, self._object_corners(data).T, out=coords.reshape(-1, buf.shape[2]))
        coords -= self._origins_in_frames
        np.einsum("kcp,kcp->cp", coords, coords, out=buf[3])  # squared distance
        coords[1:] /= np.maximum(coords[0], 1e-9)  # right, up -> tangents
        # (tangents of corners at or behind the image plane are meaningless; those cameras cast all)
        low = buf[:3].min(axis=2).T.tolist()  # per camera: nearest depth, lowest x and y tangents
        high = buf[1:].max(axis=2).T.tolist()  # per camera: highest x and y tangents, farthest distance^2
        plan = []
        for k, ((near, tx_lo, ty_lo), (tx_hi, ty_hi, far2)) in enumerate(zip(low, high)):
            if near > 1e-6:
                # pixel (i, j) looks along tangents (u_j, v_i): see DepthCamera.ray_directions
                width, height, half_w, half_h = self._pixel_params[k]
                rect = (max(0, math.ceil((1 - ty_hi / half_h) * height / 2 - 0.5 - 1e-6)),
                        min(height - 1, math.floor((1 - ty_lo / half_h) * height / 2 - 0.5 + 1e-6)),
                        max(0, math.ceil((tx_lo / half_w + 1) * width / 2 - 0.5 - 1e-6)),
                        min(width - 1, math.floor((tx_hi / half_w + 1) * width / 2 - 0.5 + 1e-6)))
                row0, row1, col0, col1 = rect
                if col1 < col0 or row1 < row0:
                    continue
                last = self._last_rects[k]
                if last is not None and last[0] == rect:  # objects that did not move: same pixels
                    dirs, rays = last[1], last[2]
                else:
                    dirs = self._grids[k][row0:row1 + 1, col0:col1 + 1].reshape(-1)
                    rays = self._index_grids[k][row0:row1 + 1, col0:col1 + 1].reshape(-1)
                    self._last_rects[k] = (rect, dirs, rays)
            else:  # a corner at or behind the camera's image plane: cast every pixel
                dirs, rays = self._dirs[k].reshape(-1), self._index_grids[k].reshape(-1)
            plan.append((k, dirs, rays, min(self.max_depth, math.sqrt(far2) * (1 + 1e-9))))
        return plan

    def _cast_into_buffers(self, data: mujoco.MjData, multi_ray: Callable[..., None] = mujoco.mj_multiRay) -> int:
        """Casts :meth:`ray_plan`; fills the first ``count`` entries of the ray / geom id /
        distance buffers (geom ids of the ray scene) and returns ``count``. (``multi_ray``
        lets the benchmark time the C calls alone.)"""
        count = 0
        plan = self.ray_plan(data)
        model, target, groups = self.rays.model, self.rays.pose(data), self.rays.groups
        for k, dirs, rays, cutoff in plan:
            end = count + len(rays)
            self._ray_buf[count:end] = rays
            multi_ray(model, target, self._origins[k], dirs, groups, 1, -1,
                      self._geomid_buf[count:end], self._dist_buf[count:end], None, len(rays), cutoff)
            count = end
        return count

    def cast(self, data: mujoco.MjData) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The rays that can reach an object: (ray index, hit scene geom id or -1, distance in m)."""
        count = self._cast_into_buffers(data)
        geomid = self.rays.scene_geom[self._geomid_buf[:count]]
        geomid[geomid == self.model.ngeom] = -1
        return self._ray_buf[:count].copy(), geomid, self._dist_buf[:count].copy()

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

        With M >= N object hits, N distinct hits are drawn uniformly; with fewer, every hit
        is kept once and the other N - M points are drawn from them with replacement (the M
        come first, in ray order). With no object visible, all N points are zeros and every
        feature is 0.
        """
        count = self._cast_into_buffers(data)
        geomid = self._geomid_buf[:count]  # ray-scene geom ids
        hits = np.flatnonzero(self._ray_is_object[geomid])
        n, m = self.num_points, hits.size
        if m == 0:
            return PointCloud(np.zeros((n, 3), np.float32), np.zeros((n, self.num_features), np.float32), 0)
        if m > n:
            pick = hits[np.argpartition(rng.random(m), n - 1)[:n]]  # the n smallest of m random keys
        elif m == n:
            pick = hits
        else:
            extra = (rng.random(n - m) * m).astype(np.intp)  # uniform over the m hits (bias < m / 2**53)
            pick = np.concatenate([hits, hits[extra]])
        depth = np.take(self._dist_buf, pick)
        if self.depth_noise > 0:
            depth = depth + rng.normal(0.0, self.depth_noise, size=n)
        ray = np.take(self._ray_buf, pick)  # (np.take is twice as fast as fancy indexing here)
        points = np.take(self._all_origins, ray, axis=0) + np.take(self._all_dirs, ray, axis=0) * depth[:, None]
        features = np.take(self._feature_table, np.take(geomid, pick), axis=0)
        return PointCloud(points.astype(np.float32), features, int(m))
