"""Batched template FK against MuJoCo's own ``mj_kinematics``: accuracy and throughput.

For each embodiment: joint counts, template size, the largest deviation of ``fk`` from
``mj_kinematics`` (run on ``full_qpos(q)``) over random configurations, and
configurations per second of

- ``fk`` on NumPy batches (``--batch`` configurations per call, repeated),
- ``fk`` on torch batches (same batch, CPU threads as torch sets them),
- a Python loop over ``mj_kinematics`` computing the same world points and normals
  (each configuration's points transformed with NumPy), the reference,

all measured in the same run, with the ratio batched / loop.
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

from kite_envs import embodiments
from kite_envs.embodiments.base import Embodiment
from kite_envs.embodiments.examples import three_finger_urdf


def reference_fk(embodiment: Embodiment, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Template points/normals by a Python loop over ``mj_kinematics`` (the ground truth)."""
    model = embodiment.model
    data = mujoco.MjData(model)
    body_ids = embodiment.template.body_ids
    local_p, local_n = embodiment.template.points, embodiment.template.normals
    full = embodiment.full_qpos(q)
    points = np.empty((len(q), len(body_ids), 3))
    normals = np.empty_like(points)
    for i in range(len(q)):
        data.qpos[:] = full[i]
        mujoco.mj_kinematics(model, data)
        rot = data.xmat[body_ids].reshape(-1, 3, 3)
        points[i] = np.einsum("kij,kj->ki", rot, local_p) + data.xpos[body_ids]
        normals[i] = np.einsum("kij,kj->ki", rot, local_n)
    return points, normals


def fk_max_error(embodiment: Embodiment, configs: int = 1000, seed: int = 0) -> tuple[float, float]:
    """Max |fk - mj_kinematics| over random configurations: (points in m, normals)."""
    q = embodiment.sample_q(np.random.default_rng(seed), configs)
    points, normals = embodiment.fk(q)
    ref_points, ref_normals = reference_fk(embodiment, q)
    return float(np.abs(points - ref_points).max()), float(np.abs(normals - ref_normals).max())


def _rate(fn: Any, per_call: int, min_seconds: float) -> float:
    fn()  # warm-up (allocations, lazy imports)
    calls, start = 0, time.perf_counter()
    while True:
        fn()
        calls += 1
        elapsed = time.perf_counter() - start
        if elapsed >= min_seconds:
            return calls * per_call / elapsed


def measure(embodiment: Embodiment, batch: int = 2048, error_configs: int = 1000,
            min_seconds: float = 1.0) -> dict[str, Any]:
    """Accuracy and NumPy/loop throughput for one embodiment (see module docstring)."""
    q = embodiment.sample_q(np.random.default_rng(1), batch)
    loop_q = q[: min(batch, 500)]
    err_p, err_n = fk_max_error(embodiment, error_configs)
    batched = _rate(lambda: embodiment.fk(q), batch, min_seconds)
    loop = _rate(lambda: reference_fk(embodiment, loop_q), len(loop_q), min_seconds)
    # one IK Jacobian of the scripted expert: FK of n+1 configurations (finite differences)
    jac_q = q[: embodiment.num_joints + 1]
    jac_batched = _rate(lambda: embodiment.fk(jac_q), 1, min_seconds)
    jac_loop = _rate(lambda: reference_fk(embodiment, jac_q), 1, min_seconds)
    # one configuration (the refinement's line search): fk takes mj_kinematics below
    # SMALL_BATCH configurations; the tree's time for it is the reason
    one_q = q[:1]
    one = _rate(lambda: embodiment.fk(one_q), 1, min_seconds)
    one_tree = _rate(lambda: embodiment._fk_batched(one_q), 1, min_seconds)
    return {
        "embodiment": embodiment.name,
        "actuated_joints": embodiment.num_joints,
        "model_joints": int(embodiment.model.njnt),
        "template_points": len(embodiment.template),
        "fk_max_error_m": err_p,
        "fk_max_normal_error": err_n,
        "error_configs": error_configs,
        "batch": batch,
        "fk_numpy_configs_per_s": batched,
        "mj_kinematics_loop_configs_per_s": loop,
        "speedup_vs_loop": batched / loop,
        "ik_jacobian_ms": 1e3 / jac_batched,
        "ik_jacobian_loop_ms": 1e3 / jac_loop,
        "fk_one_config_ms": 1e3 / one,
        "fk_one_config_tree_ms": 1e3 / one_tree,
    }


def measure_torch(embodiment: Embodiment, batch: int = 2048, min_seconds: float = 1.0) -> float:
    """Configurations per second of ``fk`` on a float64 CPU torch batch, no autograd."""
    import torch

    q = torch.from_numpy(embodiment.sample_q(np.random.default_rng(1), batch))
    with torch.no_grad():
        return _rate(lambda: embodiment.fk(q), batch, min_seconds)


def run(quick: bool = False) -> list[dict[str, Any]]:
    """Figures for the five built-ins and the example three-finger URDF hand."""
    robots = [embodiments.load(n) for n in embodiments.names()]
    with tempfile.TemporaryDirectory() as folder:
        robots.append(embodiments.load(three_finger_urdf(Path(folder))))
    seconds = 0.3 if quick else 1.5
    rows = [measure(r, min_seconds=seconds) for r in robots]
    # torch last: its worker threads stay busy a while after each call and would slow
    # the NumPy and loop measurements on a 2-core machine.
    for row, robot in zip(rows, robots):
        row["fk_torch_configs_per_s"] = measure_torch(robot, min_seconds=seconds)
    return rows


def format_table(rows: list[dict[str, Any]]) -> str:
    head = (f"{'embodiment':<16}{'joints':>7}{'model':>6}{'T':>5}{'max err (m)':>13}"
            f"{'numpy cfg/s':>13}{'M/min':>8}{'torch cfg/s':>13}{'loop cfg/s':>12}{'x loop':>8}")
    lines = [head, "-" * len(head)]
    for r in rows:
        lines.append(
            f"{r['embodiment']:<16}{r['actuated_joints']:>7}{r['model_joints']:>6}{r['template_points']:>5}"
            f"{r['fk_max_error_m']:>13.1e}{r['fk_numpy_configs_per_s']:>13,.0f}"
            f"{r['fk_numpy_configs_per_s'] * 60 / 1e6:>8.1f}{r['fk_torch_configs_per_s']:>13,.0f}"
            f"{r['mj_kinematics_loop_configs_per_s']:>12,.0f}{r['speedup_vs_loop']:>8.0f}")
    lines.append(f"(batch {rows[0]['batch']} configurations per fk call; error over "
                 f"{rows[0]['error_configs']} random configurations; joints = actuated, model = all joints)")
    lines.append("expert IK Jacobian (FK of n+1 configurations), batched vs loop: " + ", ".join(
        f"{r['embodiment']} {r['ik_jacobian_ms']:.2f} vs {r['ik_jacobian_loop_ms']:.2f} ms" for r in rows))
    lines.append("one configuration, fk (through mj_kinematics) vs the batched tree: " + ", ".join(
        f"{r['embodiment']} {r['fk_one_config_ms']:.3f} vs {r['fk_one_config_tree_ms']:.3f} ms" for r in rows))
    return "\n".join(lines)
