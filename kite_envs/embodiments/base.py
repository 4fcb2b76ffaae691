"""The ``Embodiment``: one robot, described once for environments, decoders and baselines.

An embodiment is built from a function that returns a fresh ``mujoco.MjSpec`` of the
robot alone (floating wrist + hand, see :mod:`kite_envs.embodiments.wrist`). Everything
else is derived from the compiled model, so built-in and imported robots behave alike:

- actuated joints = the joints driven by the model's actuators, in actuator order
  (= the action order of every environment);
- coupled joints = joints tied to an actuated joint by a linear joint-equality
  constraint (mirrored jaw, Shadow distal joints); ``full_qpos`` fills them in;
- template = surface points with normals sampled from the collision geoms;
- ``fk`` = batched forward kinematics of the template, exact against ``mj_kinematics``;
- self-collision: links collide with each other, except the pairs that overlap at the
  reference pose (see :mod:`kite_envs.embodiments.collision`), which every ``spec()``
  excludes.
"""

from __future__ import annotations

from functools import cached_property
from pathlib import Path
from typing import Any, Callable

import mujoco
import numpy as np

from kite_envs.embodiments.collision import add_exclusions, overlapping_links, set_robot_contacts
from kite_envs.embodiments.wrist import WRIST_BODY, WRIST_JOINTS
from kite_envs.kinematics import KinematicTree
from kite_envs.template import SurfaceTemplate, build_template

_CHUNK = 2048  # configurations per FK block: keeps temporaries in cache
# At most this many configurations go through MuJoCo's own kinematics, one at a time: the
# batched tree's cost is mostly per body, nearly independent of the batch (0.4-0.6 ms for
# one hand configuration against 0.05-0.1 ms through mj_kinematics), and the test-time
# refinement's line search evaluates one configuration at a time. Past a few, the tree wins.
SMALL_BATCH = 4


class Embodiment:
    """A robot on the floating wrist.

    Args:
        name: registry name, e.g. ``"WujiHand"``; env ids are ``KITE/<Task>-<name>-v0``.
        build_spec: returns a fresh spec of the robot alone each call.
        description: one line for tables and docs.
        template_size: approximate number of template points.
    """

    def __init__(self, name: str, build_spec: Callable[[], mujoco.MjSpec], description: str = "",
                 template_size: int = 256) -> None:
        self.name = name
        self.description = description
        #: The robot file an imported embodiment was read from (None for built-ins).
        self.source: Path | None = None
        self._build_spec = lambda: set_robot_contacts(build_spec())
        self.model: mujoco.MjModel = self._build_spec().compile()
        model = self.model

        joint_ids = []
        for a in range(model.nu):
            if int(model.actuator_trntype[a]) != int(mujoco.mjtTrn.mjTRN_JOINT):
                raise ValueError(f"{name}: actuator '{model.actuator(a).name}' does not drive a joint; "
                                 "only joint actuators are supported")
            joint_ids.append(int(model.actuator_trnid[a, 0]))
        if len(set(joint_ids)) != len(joint_ids):
            raise ValueError(f"{name}: several actuators drive the same joint")
        self._actuated_joint_ids = np.array(joint_ids, dtype=np.int64)
        #: Actuated joint names, in action order (wrist first).
        self.joint_names: tuple[str, ...] = tuple(model.joint(j).name for j in joint_ids)
        if self.joint_names[:6] != WRIST_JOINTS:
            raise ValueError(f"{name}: the first six actuators must drive the floating wrist")
        if not model.jnt_limited[joint_ids].all():
            free = [self.joint_names[i] for i in np.flatnonzero(~model.jnt_limited[joint_ids].astype(bool))]
            raise ValueError(f"{name}: actuated joints without limits: {free}")
        #: (n, 2) lower/upper limits of the actuated joints, metres or radians.
        self.joint_limits: np.ndarray = model.jnt_range[joint_ids].astype(np.float64).copy()
        self._coupling_matrix, self._coupling_offset = self._linear_coupling()

        reference = self.clip(np.zeros(self.num_joints))
        #: Body-name pairs that never collide: they overlap or touch at the reference pose.
        self.self_collision_exclusions: tuple[tuple[str, str], ...] = tuple(
            overlapping_links(model, self.full_qpos(reference)))
        self._build_spec = lambda: add_exclusions(set_robot_contacts(build_spec()), self.self_collision_exclusions)
        self.model = model = self._build_spec().compile()

        hand_bodies = {b for b in range(1, model.nbody) if self._is_below_wrist(b)}
        #: Surface template, points in their body frames (see :class:`SurfaceTemplate`).
        self.template: SurfaceTemplate = build_template(model, hand_bodies, template_size)
        self._tree = KinematicTree(model, np.unique(self.template.body_ids))
        self._segments = self._template_segments()
        self._fk_data: mujoco.MjData | None = None  # for the one-by-one FK of small batches
        self._moves = self._moves_matrix()

    # ----------------------------------------------------------------- description
    @property
    def num_joints(self) -> int:
        """Number of actuated joints n (the action dimension)."""
        return len(self.joint_names)

    @property
    def hand_joint_names(self) -> tuple[str, ...]:
        """Actuated joints of the hand or gripper (all but the six wrist joints)."""
        return self.joint_names[6:]

    def spec(self) -> mujoco.MjSpec:
        """A fresh ``MjSpec`` of the robot alone; environments attach it into scenes."""
        return self._build_spec()

    def __repr__(self) -> str:
        return (f"Embodiment({self.name!r}, joints={self.num_joints}, model_joints={self.model.njnt}, "
                f"template={len(self.template)})")

    # ----------------------------------------------------------------- joints
    def full_qpos(self, q: np.ndarray) -> np.ndarray:
        """All joint positions of ``model`` from actuated positions.

        Args:
            q: (B, n) or (n,) actuated joint positions (metres / radians), action order.

        Returns:
            (B, model.nq) or (model.nq,): actuated joints copied, coupled joints filled
            in by their coupling rule, any other joint at its reference position.
        """
        q = np.asarray(q, dtype=np.float64)
        self._check_q(q)
        return q @ self._coupling_matrix.T + self._coupling_offset

    def clip(self, q: np.ndarray) -> np.ndarray:
        """``q`` clipped to the joint limits."""
        return np.clip(q, self.joint_limits[:, 0], self.joint_limits[:, 1])

    def sample_q(self, rng: np.random.Generator, batch: int) -> np.ndarray:
        """(batch, n) configurations uniform within the joint limits."""
        lo, hi = self.joint_limits.T
        return lo + (hi - lo) * rng.uniform(size=(batch, self.num_joints))

    def joint_mask(self, point_indices: Any) -> np.ndarray:
        """Bool (n,): actuated joints that move any of the given template points.

        A joint moves a point when it (or a joint coupled to it) is an ancestor of the
        point's body. The six wrist joints move every point.
        """
        idx = np.asarray(point_indices, dtype=np.int64).reshape(-1)
        if idx.size and (idx.min() < 0 or idx.max() >= len(self.template)):
            raise IndexError(f"template point indices must lie in [0, {len(self.template)})")
        return self._moves[:, idx].any(axis=1)

    # ----------------------------------------------------------------- kinematics
    def fk(self, q: Any) -> tuple[Any, Any]:
        """Batched forward kinematics of the template.

        Args:
            q: (B, n) actuated joint positions, ``np.ndarray`` or ``torch.Tensor``
                (torch keeps gradients, for decoder training).

        Returns:
            points (B, T, 3) in metres and unit normals (B, T, 3), world frame, the same
            array type as ``q``.
        """
        if isinstance(q, np.ndarray):
            q = np.asarray(q, dtype=np.float64)
            self._check_q(q, batched=True)
            if q.shape[0] <= SMALL_BATCH:
                return self._fk_one_by_one(q)
            return self._fk_batched(q)
        return self._fk_torch(q)

    def _fk_batched(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Template FK of (B, n) float64 configurations through the vectorised tree."""
        batch, size = q.shape[0], len(self.template)
        points = np.empty((batch, size, 3))
        normals = np.empty((batch, size, 3))
        for start in range(0, batch, _CHUNK):
            block = slice(start, start + _CHUNK)
            poses = self._tree.body_poses(self.full_qpos(q[block]))
            for body, span, lift_points, lift_normals in self._segments:
                rot, pos = poses[body]
                n = rot.shape[0]
                affine = np.concatenate([rot.reshape(n, 9), pos], axis=1)
                np.matmul(affine, lift_points, out=points[block, span].reshape(n, -1))
                np.matmul(affine[:, :9], lift_normals, out=normals[block, span].reshape(n, -1))
        return points, normals

    def _fk_one_by_one(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Template FK of a few (B, n) float64 configurations through ``mj_kinematics``."""
        if self._fk_data is None:
            self._fk_data = mujoco.MjData(self.model)
        data, bodies = self._fk_data, self.template.body_ids
        full = self.full_qpos(q)
        rot = np.empty((len(q), len(bodies), 9))
        pos = np.empty((len(q), len(bodies), 3))
        for i, qpos in enumerate(full):
            data.qpos[:] = qpos
            mujoco.mj_kinematics(self.model, data)
            rot[i] = data.xmat[bodies]
            pos[i] = data.xpos[bodies]
        rot = rot.reshape(len(q), len(bodies), 3, 3)
        points = np.einsum("btij,tj->bti", rot, self.template.points) + pos
        normals = np.einsum("btij,tj->bti", rot, self.template.normals)
        return points, normals

    def _fk_torch(self, q: Any) -> tuple[Any, Any]:
        """Template FK of a (B, n) tensor through the tree, differentiable."""
        import torch

        if not isinstance(q, torch.Tensor):
            raise TypeError(f"q must be a numpy.ndarray or torch.Tensor, got {type(q).__name__}")
        self._check_q(q, batched=True)
        coupling = torch.as_tensor(self._coupling_matrix, dtype=q.dtype, device=q.device)
        offset = torch.as_tensor(self._coupling_offset, dtype=q.dtype, device=q.device)
        poses = self._tree.body_poses(q @ coupling.T + offset)
        pts, nrms = [], []
        for body, _span, lift_points, lift_normals in self._segments:
            rot, pos = poses[body]
            affine = torch.cat([rot.reshape(-1, 9), pos], dim=1)
            pts.append((affine @ _as(lift_points, q)).reshape(q.shape[0], -1, 3))
            nrms.append((affine[:, :9] @ _as(lift_normals, q)).reshape(q.shape[0], -1, 3))
        return torch.cat(pts, dim=1), torch.cat(nrms, dim=1)

    # ----------------------------------------------------------------- internals
    def _check_q(self, q: Any, batched: bool = False) -> None:
        shape = tuple(q.shape)
        ok = (len(shape) == 2 or (not batched and len(shape) == 1)) and shape[-1] == self.num_joints
        if not ok:
            want = f"(B, {self.num_joints})" if batched else f"(B, {self.num_joints}) or ({self.num_joints},)"
            raise ValueError(f"{self.name}: q must have shape {want} (joint order: embodiment.joint_names), "
                             f"got {shape}")

    def _is_below_wrist(self, body: int) -> bool:
        wrist = self.model.body(WRIST_BODY).id
        b = int(self.model.body_parentid[body])
        while b > 0:
            if b == wrist:
                return True
            b = int(self.model.body_parentid[b])
        return False

    def _linear_coupling(self) -> tuple[np.ndarray, np.ndarray]:
        """(nq, n) matrix A and (nq,) offset c with qpos = A q + c."""
        model = self.model
        matrix = np.zeros((model.nq, self.num_joints))
        offset = model.qpos0.astype(np.float64).copy()
        for i, j in enumerate(self._actuated_joint_ids):
            matrix[model.jnt_qposadr[j], i] = 1.0
            offset[model.jnt_qposadr[j]] = 0.0
        resolved = {int(j): i for i, j in enumerate(self._actuated_joint_ids)}
        rules = []
        for e in range(model.neq):
            if int(model.eq_type[e]) != int(mujoco.mjtEq.mjEQ_JOINT) or not model.eq_active0[e]:
                continue
            follower, leader = int(model.eq_obj1id[e]), int(model.eq_obj2id[e])
            poly = model.eq_data[e, :5]
            if leader < 0:
                raise ValueError(f"{self.name}: joint equality '{model.equality(e).name}' fixes a joint; "
                                 "only couplings between two joints are supported")
            if np.any(np.abs(poly[2:]) > 0):
                raise ValueError(f"{self.name}: joint equality '{model.equality(e).name}' is not linear")
            rules.append((follower, leader, poly[0], poly[1]))
        # Resolve chains of couplings (a follows b follows an actuated joint).
        while rules:
            progress = False
            for rule in list(rules):
                follower, leader, a0, a1 = rule
                if leader not in resolved:
                    continue
                fa, la = model.jnt_qposadr[follower], model.jnt_qposadr[leader]
                # MuJoCo: q_f - q0_f = a0 + a1 (q_l - q0_l)
                matrix[fa] = a1 * matrix[la]
                offset[fa] = model.qpos0[fa] + a0 + a1 * (offset[la] - model.qpos0[la])
                resolved[follower] = -1
                rules.remove(rule)
                progress = True
            if not progress:
                names = [model.joint(r[0]).name for r in rules]
                raise ValueError(f"{self.name}: coupled joints {names} do not lead to an actuated joint")
        return matrix, offset

    def _template_segments(self) -> list[tuple[int, slice, np.ndarray, np.ndarray]]:
        """Per body: (body id, its slice of the template, lift matrices).

        A body pose flattened as ``[R.ravel(), t]`` (12,) times the (12, 3*Tb) lift matrix
        gives the body's template points in the world frame, flattened; the first nine
        rows alone rotate the normals. One matrix product per body, BLAS-friendly.
        """
        segments = []
        for body in np.unique(self.template.body_ids):
            idx = np.flatnonzero(self.template.body_ids == body)
            span = slice(int(idx[0]), int(idx[-1]) + 1)
            segments.append((int(body), span, _lift(self.template.points[span], True),
                             _lift(self.template.normals[span], False)))
        return segments

    def _moves_matrix(self) -> np.ndarray:
        """(n, T) bool: actuated joint i moves template point t."""
        model = self.model
        n, T = self.num_joints, len(self.template)
        moves = np.zeros((n, T), dtype=bool)
        # Which actuated joints drive each qpos entry (itself or through a coupling).
        drives = self._coupling_matrix != 0  # (nq, n)
        for t, body in enumerate(self.template.body_ids):
            b = int(body)
            while b > 0:
                for j in range(model.body_jntadr[b], model.body_jntadr[b] + model.body_jntnum[b]):
                    moves[:, t] |= drives[model.jnt_qposadr[j]]
                b = int(model.body_parentid[b])
        return moves

    @cached_property
    def body_names(self) -> tuple[str, ...]:
        """Names of all bodies of ``model`` (index = body id)."""
        return tuple(self.model.body(b).name for b in range(self.model.nbody))


def _lift(vectors: np.ndarray, with_translation: bool) -> np.ndarray:
    """(12 or 9, 3*K) matrix L with ``[R.ravel(), t] @ L == (vectors @ R.T + t).ravel()``."""
    k = vectors.shape[0]
    lift = np.zeros((12 if with_translation else 9, k, 3))
    for i in range(3):
        for j in range(3):
            lift[3 * i + j, :, i] = vectors[:, j]
        if with_translation:
            lift[9 + i, :, i] = 1.0
    return lift.reshape(lift.shape[0], 3 * k)


def _as(array: np.ndarray, like: Any) -> Any:
    if isinstance(like, np.ndarray):
        return array
    import torch

    return torch.as_tensor(array, dtype=like.dtype, device=like.device)
