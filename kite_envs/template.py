"""Surface point templates generated from a robot's collision geometry.

A template is a fixed set of points on the robot's surface with outward unit
normals, each expressed in the frame of the body (link) it belongs to. It exists
for any robot, built-in or imported, because it is derived from the compiled
collision geoms alone (spheres, capsules, cylinders, boxes, ellipsoids, meshes).

Point budget: proportional to each geom's surface area times a weight, the weight
being larger on *distal* bodies (leaves of the kinematic tree: fingertips,
gripper pads), so contact-rich parts are sampled more densely. Points inside a
geom are spread evenly by farthest-point sampling from a dense, fixed-seed
candidate set, so the template is identical on every run and machine.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from kite_envs.kinematics import quat_to_mat

_G = mujoco.mjtGeom
DISTAL_WEIGHT = 4.0  # sampling density on leaf bodies relative to the rest
_CANDIDATES_PER_POINT = 40
_SEED = 20260620


@dataclass(frozen=True)
class SurfaceTemplate:
    """T surface points of a robot, each in its own body frame.

    Attributes:
        points: (T, 3) metres, body frame of ``body_names[i]``.
        normals: (T, 3) outward unit normals, same frame.
        body_ids: (T,) body index in the embodiment's ``model``; points are sorted by it.
        body_names: (T,) body names in the embodiment's ``model``.
        geom_ids: (T,) collision geom each point was sampled from.
        distal: (T,) True for points on leaf bodies (fingertips, pads).
    """

    points: np.ndarray
    normals: np.ndarray
    body_ids: np.ndarray
    body_names: np.ndarray
    geom_ids: np.ndarray
    distal: np.ndarray

    def __len__(self) -> int:
        return int(self.points.shape[0])


def collision_geoms(model: mujoco.MjModel, bodies: set[int]) -> list[int]:
    """Geoms of ``bodies`` that take part in collisions (contype or conaffinity set)."""
    return [
        g for g in range(model.ngeom)
        if int(model.geom_bodyid[g]) in bodies
        and (model.geom_contype[g] or model.geom_conaffinity[g])
        and int(model.geom_type[g]) not in (_G.mjGEOM_PLANE, _G.mjGEOM_HFIELD)
    ]


def leaf_bodies(model: mujoco.MjModel, bodies: set[int]) -> set[int]:
    """Bodies among ``bodies`` with no child body that carries collision geometry."""
    with_geoms = {int(model.geom_bodyid[g]) for g in collision_geoms(model, bodies)}
    parents_of_geom_bodies = set()
    for b in with_geoms:
        p = int(model.body_parentid[b])
        while p > 0:
            parents_of_geom_bodies.add(p)
            p = int(model.body_parentid[p])
    return with_geoms - parents_of_geom_bodies


def build_template(model: mujoco.MjModel, bodies: set[int], target_size: int = 256) -> SurfaceTemplate:
    """Sample a surface template of about ``target_size`` points on ``bodies``.

    Raises:
        ValueError: if the bodies have no collision geometry.
    """
    geoms = collision_geoms(model, bodies)
    if not geoms:
        raise ValueError("the robot has no collision geometry to build a contact template from")
    leaves = leaf_bodies(model, bodies)
    areas = np.array([_surface_area(model, g) for g in geoms])
    weights = np.array([DISTAL_WEIGHT if int(model.geom_bodyid[g]) in leaves else 1.0 for g in geoms])
    share = areas * weights
    counts = np.maximum(3, np.round(target_size * share / share.sum())).astype(int)

    rng = np.random.default_rng(_SEED)
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)  # reference pose qpos0, to find surface buried at joints
    pts, nrm, gids = [], [], []
    for g, n in zip(geoms, counts):
        cand_p, cand_n = _sample_geom(model, g, n * _CANDIDATES_PER_POINT, rng)
        rot = quat_to_mat(model.geom_quat[g])
        cand_p, cand_n = cand_p @ rot.T + model.geom_pos[g], cand_n @ rot.T
        # Drop surface buried in another geom of the same link (it can never touch anything)
        # or of the parent/child link at the reference pose (joint faces, mostly covered).
        body = int(model.geom_bodyid[g])
        near = [h for h in geoms if h != g and _adjacent(model, body, int(model.geom_bodyid[h]))]
        world = cand_p @ data.xmat[body].reshape(3, 3).T + data.xpos[body]
        exposed = np.ones(len(cand_p), dtype=bool)
        for h in near:
            exposed &= ~_inside_world(data, model, h, world)
        if not exposed.any():
            continue
        cand_p, cand_n = cand_p[exposed], cand_n[exposed]
        pick = farthest_point_indices(cand_p, n)
        pts.append(cand_p[pick])
        nrm.append(cand_n[pick])
        gids.append(np.full(len(pick), g))
    points = np.concatenate(pts)
    normals = np.concatenate(nrm)
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    geom_ids = np.concatenate(gids)
    body_ids = model.geom_bodyid[geom_ids].astype(np.int64)
    order = np.argsort(body_ids, kind="stable")
    body_ids = body_ids[order]
    return SurfaceTemplate(
        points=points[order],
        normals=normals[order],
        body_ids=body_ids,
        body_names=np.array([model.body(b).name for b in body_ids]),
        geom_ids=geom_ids[order],
        distal=np.array([b in leaves for b in body_ids]),
    )


def farthest_point_indices(points: np.ndarray, count: int) -> np.ndarray:
    """Indices of ``count`` points spread evenly by greedy farthest-point sampling."""
    count = min(count, len(points))
    chosen = np.empty(count, dtype=np.int64)
    chosen[0] = 0
    dist = np.linalg.norm(points - points[0], axis=1)
    for i in range(1, count):
        chosen[i] = int(np.argmax(dist))
        dist = np.minimum(dist, np.linalg.norm(points - points[chosen[i]], axis=1))
    return chosen


def geom_corners(model: mujoco.MjModel, g: int) -> np.ndarray:
    """(k, 3) points where geom ``g`` reaches farthest, in its geom frame (m): a box's 8
    corners, a mesh's vertices, a cylinder's two rims (16 points each). A round geom
    (sphere, capsule, ellipsoid) has none: its surface samples approach its extremes
    smoothly, while a flat face's samples stop short of its edges by up to their spacing."""
    kind = int(model.geom_type[g])
    s = model.geom_size[g]
    if kind == _G.mjGEOM_BOX:
        signs = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], dtype=np.float64)
        return signs * s
    if kind == _G.mjGEOM_MESH:
        return _mesh(model, g)[0]
    if kind == _G.mjGEOM_CYLINDER:
        phi = np.linspace(0.0, 2 * np.pi, 16, endpoint=False)
        rim = np.stack([s[0] * np.cos(phi), s[0] * np.sin(phi)], axis=1)
        return np.concatenate([np.c_[rim, np.full(len(phi), z)] for z in (-s[1], s[1])])
    return np.zeros((0, 3))


def _surface_area(model: mujoco.MjModel, g: int) -> float:
    kind = int(model.geom_type[g])
    s = model.geom_size[g]
    if kind == _G.mjGEOM_SPHERE:
        return 4 * np.pi * s[0] ** 2
    if kind == _G.mjGEOM_CAPSULE:
        return 4 * np.pi * s[0] ** 2 + 2 * np.pi * s[0] * 2 * s[1]
    if kind == _G.mjGEOM_CYLINDER:
        return 2 * np.pi * s[0] ** 2 + 2 * np.pi * s[0] * 2 * s[1]
    if kind == _G.mjGEOM_BOX:
        return 8 * (s[0] * s[1] + s[1] * s[2] + s[0] * s[2])
    if kind == _G.mjGEOM_ELLIPSOID:
        p = 1.6075  # Knud Thomsen's approximation
        a, b, c = s
        return 4 * np.pi * (((a * b) ** p + (a * c) ** p + (b * c) ** p) / 3) ** (1 / p)
    if kind == _G.mjGEOM_MESH:
        verts, faces = _mesh(model, g)
        return float(_triangle_areas(verts, faces).sum())
    raise ValueError(f"geom type {_G(kind).name} is not supported for templates")


def _sample_geom(model: mujoco.MjModel, g: int, n: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """n area-uniform surface samples (points, outward normals) in the geom frame."""
    kind = int(model.geom_type[g])
    s = model.geom_size[g]
    if kind == _G.mjGEOM_SPHERE:
        d = _unit_vectors(rng, n)
        return d * s[0], d
    if kind in (_G.mjGEOM_CAPSULE, _G.mjGEOM_CYLINDER):
        r, h = s[0], s[1]
        side = 2 * np.pi * r * 2 * h
        ends = 4 * np.pi * r**2 if kind == _G.mjGEOM_CAPSULE else 2 * np.pi * r**2
        n_side = int(round(n * side / (side + ends)))
        phi = rng.uniform(0, 2 * np.pi, n_side)
        z = rng.uniform(-h, h, n_side)
        side_n = np.stack([np.cos(phi), np.sin(phi), np.zeros(n_side)], 1)
        side_p = side_n * r + np.stack([np.zeros(n_side), np.zeros(n_side), z], 1)
        n_end = n - n_side
        if kind == _G.mjGEOM_CAPSULE:
            d = _unit_vectors(rng, n_end)
            end_p = d * r + np.sign(d[:, 2:3] + 1e-12) * np.array([0.0, 0.0, h])
            end_n = d
        else:
            rad = r * np.sqrt(rng.uniform(0, 1, n_end))
            phi = rng.uniform(0, 2 * np.pi, n_end)
            top = rng.uniform(size=n_end) < 0.5
            zc = np.where(top, h, -h)
            end_p = np.stack([rad * np.cos(phi), rad * np.sin(phi), zc], 1)
            end_n = np.stack([np.zeros(n_end), np.zeros(n_end), np.where(top, 1.0, -1.0)], 1)
        return np.concatenate([side_p, end_p]), np.concatenate([side_n, end_n])
    if kind == _G.mjGEOM_BOX:
        face_area = np.array([s[1] * s[2], s[1] * s[2], s[0] * s[2], s[0] * s[2], s[0] * s[1], s[0] * s[1]])
        face = rng.choice(6, size=n, p=face_area / face_area.sum())
        axis = face // 2
        sign = np.where(face % 2 == 0, 1.0, -1.0)
        p = rng.uniform(-1, 1, (n, 3)) * s
        p[np.arange(n), axis] = sign * s[axis]
        normals = np.zeros((n, 3))
        normals[np.arange(n), axis] = sign
        return p, normals
    if kind == _G.mjGEOM_ELLIPSOID:
        d = _unit_vectors(rng, n)
        p = d * s
        normals = p / s**2
        return p, normals / np.linalg.norm(normals, axis=1, keepdims=True)
    if kind == _G.mjGEOM_MESH:
        verts, faces = _mesh(model, g)
        areas = _triangle_areas(verts, faces)
        tri = rng.choice(len(faces), size=n, p=areas / areas.sum())
        u, v = rng.uniform(size=(2, n))
        flip = u + v > 1
        u[flip], v[flip] = 1 - u[flip], 1 - v[flip]
        a, b, c = (verts[faces[tri, k]] for k in range(3))
        p = a + u[:, None] * (b - a) + v[:, None] * (c - a)
        normals = np.cross(b - a, c - a)
        return p, normals / np.linalg.norm(normals, axis=1, keepdims=True)
    raise ValueError(f"geom type {_G(kind).name} is not supported for templates")


def _adjacent(model: mujoco.MjModel, a: int, b: int) -> bool:
    return a == b or int(model.body_parentid[a]) == b or int(model.body_parentid[b]) == a


def _inside_world(data: mujoco.MjData, model: mujoco.MjModel, g: int, points: np.ndarray,
                  tolerance: float = 5e-4) -> np.ndarray:
    """World points inside geom ``g`` (posed in ``data``) or within ``tolerance`` (m) of its surface.

    Exact for primitives; meshes are treated as never covering other geoms.
    """
    p = (points - data.geom_xpos[g]) @ data.geom_xmat[g].reshape(3, 3)  # into the geom frame
    kind = int(model.geom_type[g])
    s = model.geom_size[g]
    if kind == _G.mjGEOM_SPHERE:
        sdf = np.linalg.norm(p, axis=1) - s[0]
    elif kind == _G.mjGEOM_CAPSULE:
        z = np.clip(p[:, 2], -s[1], s[1])
        sdf = np.linalg.norm(p - np.stack([0 * z, 0 * z, z], 1), axis=1) - s[0]
    elif kind == _G.mjGEOM_CYLINDER:
        radial = np.linalg.norm(p[:, :2], axis=1) - s[0]
        sdf = np.maximum(radial, np.abs(p[:, 2]) - s[1])
    elif kind == _G.mjGEOM_BOX:
        sdf = (np.abs(p) - s[:3]).max(axis=1)
    elif kind == _G.mjGEOM_ELLIPSOID:
        sdf = (np.linalg.norm(p / s, axis=1) - 1.0) * s.min()
    else:
        return np.zeros(len(points), dtype=bool)
    return sdf < tolerance


def _unit_vectors(rng: np.random.Generator, n: int) -> np.ndarray:
    v = rng.normal(size=(n, 3))
    return v / np.linalg.norm(v, axis=1, keepdims=True)


def _mesh(model: mujoco.MjModel, g: int) -> tuple[np.ndarray, np.ndarray]:
    """Vertices (in the geom frame, as MuJoCo compiles them) and faces of a mesh geom."""
    m = int(model.geom_dataid[g])
    v0, nv = model.mesh_vertadr[m], model.mesh_vertnum[m]
    f0, nf = model.mesh_faceadr[m], model.mesh_facenum[m]
    return model.mesh_vert[v0:v0 + nv].astype(np.float64), model.mesh_face[f0:f0 + nf]


def _triangle_areas(verts: np.ndarray, faces: np.ndarray) -> np.ndarray:
    a, b, c = (verts[faces[:, k]] for k in range(3))
    return 0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1)
