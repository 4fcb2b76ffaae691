"""Batched forward kinematics of a MuJoCo kinematic tree, in NumPy or torch.

The tree is read once from a compiled ``mujoco.MjModel`` (hinge and slide joints
only; the robots of this suite have no ball or free joints). Evaluation follows
MuJoCo's own ``mj_kinematics`` step by step - parent frame, body offset, then each
joint of the body in order, hinges rotating about their anchor - so results match
``mj_kinematics`` to floating-point precision. Every operation is vectorised over
the batch of configurations; the only Python loop is over bodies (tens of them).

Frames: world frame = the model's world body. Rotations are 3x3 matrices whose
columns are the body axes expressed in the world frame; positions in metres,
joint angles in radians.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import mujoco
import numpy as np

_HINGE = int(mujoco.mjtJoint.mjJNT_HINGE)
_SLIDE = int(mujoco.mjtJoint.mjJNT_SLIDE)


def quat_to_mat(quat_wxyz: np.ndarray) -> np.ndarray:
    """Rotation matrix of a unit quaternion given as (w, x, y, z)."""
    mat = np.zeros(9)
    mujoco.mju_quat2Mat(mat, np.asarray(quat_wxyz, dtype=np.float64))
    return mat.reshape(3, 3)


def _cross_matrix(axis: np.ndarray) -> np.ndarray:
    x, y, z = axis
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])


@dataclass(frozen=True)
class _Joint:
    kind: int  # _HINGE or _SLIDE
    qpos_adr: int
    qpos_ref: float  # MuJoCo measures joint displacement from qpos0
    axis: np.ndarray  # (3,) unit, body frame
    anchor: np.ndarray  # (3,) body frame
    cross: np.ndarray  # (3,3) K with K @ v = axis x v
    cross_sq: np.ndarray  # (3,3) K @ K
    has_anchor: bool  # anchor off the body origin: the hinge also translates the body


@dataclass(frozen=True)
class _Body:
    index: int
    parent: int
    pos: np.ndarray  # (3,) offset in the parent frame
    rot: np.ndarray  # (3,3) orientation relative to the parent frame
    joints: tuple[_Joint, ...]


class KinematicTree:
    """Forward kinematics of selected bodies of a compiled model.

    Args:
        model: compiled model; only hinge and slide joints are supported.
        bodies: indices of the bodies whose world poses are needed; their
            ancestors are evaluated too, everything else is skipped.
    """

    def __init__(self, model: mujoco.MjModel, bodies: np.ndarray | list[int]) -> None:
        wanted = set(int(b) for b in bodies)
        for b in list(wanted):
            while b > 0:
                b = int(model.body_parentid[b])
                wanted.add(b)
        wanted.discard(0)
        self.nq = int(model.nq)
        self._bodies: list[_Body] = []
        for b in sorted(wanted):  # MuJoCo numbers parents before children
            joints = []
            for j in range(model.body_jntadr[b], model.body_jntadr[b] + model.body_jntnum[b]):
                kind = int(model.jnt_type[j])
                if kind not in (_HINGE, _SLIDE):
                    raise ValueError(
                        f"joint '{model.joint(j).name}' has type {mujoco.mjtJoint(kind).name}; "
                        "batched kinematics supports hinge and slide joints only"
                    )
                axis = np.array(model.jnt_axis[j], dtype=np.float64)
                cross = _cross_matrix(axis)
                adr = int(model.jnt_qposadr[j])
                joints.append(
                    _Joint(kind, adr, float(model.qpos0[adr]), axis,
                           np.array(model.jnt_pos[j], dtype=np.float64), cross, cross @ cross,
                           bool(np.any(model.jnt_pos[j] != 0)))
                )
            self._bodies.append(
                _Body(b, int(model.body_parentid[b]), np.array(model.body_pos[b], dtype=np.float64),
                      quat_to_mat(model.body_quat[b]), tuple(joints))
            )

    def body_poses(self, qpos: Any) -> dict[int, tuple[Any, Any]]:
        """World poses of the selected bodies and their ancestors.

        Args:
            qpos: (B, nq) joint positions of the model, ``np.ndarray`` or ``torch.Tensor``.

        Returns:
            body index -> (R, t): R (B, 3, 3) or (3, 3) for bodies no joint moves,
            t (B, 3) or (3,), in the world frame, same array type as ``qpos``.
        """
        xp, const = _namespace(qpos)
        poses: dict[int, tuple[Any, Any]] = {0: (const(np.eye(3)), const(np.zeros(3)))}
        for body in self._bodies:
            r_parent, t_parent = poses[body.parent]
            rot = r_parent @ const(body.rot)
            pos = t_parent + _apply(r_parent, const(body.pos))
            for joint in body.joints:
                disp = qpos[:, joint.qpos_adr] - joint.qpos_ref  # (B,)
                if joint.kind == _SLIDE:
                    pos = pos + _apply(rot, const(joint.axis)) * disp[:, None]
                    continue
                # Rodrigues: rot @ (I + sin K + (1 - cos) K^2), K = [axis]x, about the anchor
                anchor = pos + _apply(rot, const(joint.anchor)) if joint.has_anchor else pos
                s = xp.sin(disp)[:, None, None]
                c = xp.cos(disp)[:, None, None]
                rot = rot + s * _times_const(rot, const(joint.cross)) + (1.0 - c) * _times_const(
                    rot, const(joint.cross_sq))
                pos = anchor - _apply(rot, const(joint.anchor)) if joint.has_anchor else pos
            poses[body.index] = (rot, pos)
        return poses


def _apply(rot: Any, vec: Any) -> Any:
    """rot (…,3,3) times a single vector (3,) -> (…,3)."""
    return rot @ vec


def _times_const(rot: Any, const: Any) -> Any:
    """rot (…,3,3) @ a constant (3,3), as one flat matrix product (BLAS, not a batched loop)."""
    return (rot.reshape(-1, 3) @ const).reshape(rot.shape)


def _namespace(array: Any) -> tuple[Any, Any]:
    """(module, constant-maker) for NumPy arrays or torch tensors."""
    if isinstance(array, np.ndarray):
        return np, lambda c: c
    import torch

    if isinstance(array, torch.Tensor):
        return torch, lambda c: torch.as_tensor(c, dtype=array.dtype, device=array.device)
    raise TypeError(f"expected a numpy.ndarray or torch.Tensor, got {type(array).__name__}")
