"""Point clouds: ray casting (the env's sensor) against EGL depth + segmentation rendering.

Both produce the same thing - object points seen from the env's cameras - on the same
scene state (CubePick-Gripper, the jaws around the cube). Rendering needs an OpenGL
context (``MUJOCO_GL=egl``); without one the rendering column says why it is missing.
"""

from __future__ import annotations

import math
import os
import time
from typing import Any

import gymnasium as gym
import mujoco
import numpy as np

import kite_envs
from kite_envs.scene import DepthCamera, default_cameras
from kite_envs.sensing import RayCaster


def _scene_state(env_id: str = "KITE/CubePick-Gripper-v0", steps: int = 25) -> gym.Env:
    env = gym.make(env_id)
    expert = kite_envs.make_expert(env)
    obs, _ = env.reset(seed=0)
    expert.reset()
    for _ in range(steps):
        obs, *_ = env.step(expert.act(obs))
    return env


def _rate(fn, seconds: float) -> float:
    fn()
    calls, start = 0, time.perf_counter()
    while time.perf_counter() - start < seconds:
        fn()
        calls += 1
    return (time.perf_counter() - start) / calls * 1e3  # ms per call


class DepthRenderer:
    """Object points from rendered depth + segmentation images of the same cameras."""

    def __init__(self, model: mujoco.MjModel, cameras: tuple[DepthCamera, ...], object_geoms: np.ndarray) -> None:
        res = cameras[0].width
        model.vis.global_.offwidth = max(model.vis.global_.offwidth, res)
        model.vis.global_.offheight = max(model.vis.global_.offheight, res)
        model.vis.global_.fovy = cameras[0].fovy
        self.depth = mujoco.Renderer(model, res, res)
        self.depth.enable_depth_rendering()
        self.seg = mujoco.Renderer(model, res, res)
        self.seg.enable_segmentation_rendering()
        self.cameras = []
        for c in cameras:
            cam = mujoco.MjvCamera()
            offset = np.subtract(c.position, c.target)
            cam.lookat[:] = c.target
            cam.distance = float(np.linalg.norm(offset))
            cam.azimuth = math.degrees(math.atan2(-offset[1], -offset[0])) + 180.0
            cam.elevation = -math.degrees(math.asin(offset[2] / cam.distance))
            self.cameras.append((cam, c))
        self.is_object = np.zeros(model.ngeom, dtype=bool)
        self.is_object[object_geoms] = True

    def points(self, data: mujoco.MjData) -> np.ndarray:
        out = []
        for cam, spec in self.cameras:
            self.depth.update_scene(data, cam)
            depth = self.depth.render()
            self.seg.update_scene(data, cam)
            seg = self.seg.render()
            geom = seg[..., 0]
            mask = (seg[..., 1] == int(mujoco.mjtObj.mjOBJ_GEOM)) & self.is_object[np.clip(geom, 0, None)]
            dirs = spec.ray_directions().reshape(spec.height, spec.width, 3)
            forward = np.subtract(spec.target, spec.position)
            forward /= np.linalg.norm(forward)
            # depth images hold distance along the optical axis, not along the ray
            out.append(np.asarray(spec.position) + dirs[mask] * (depth[mask] / (dirs[mask] @ forward))[:, None])
        return np.concatenate(out) if out else np.zeros((0, 3))

    def close(self) -> None:
        self.depth.close()
        self.seg.close()


def run(quick: bool = False) -> list[dict[str, Any]]:
    env = _scene_state()
    u = env.unwrapped
    seconds = 0.2 if quick else 1.0
    rows = []
    egl_error = None
    for count in (1, 2, 3, 4):
        for res in (24, 40, 64, 96):
            cams = default_cameras(count, res)
            caster = RayCaster(u.model, cams, u._object_geoms, [u._object_geoms], 512)
            rng = np.random.default_rng(0)
            row = {"cameras": count, "resolution": res, "rays": count * res * res,
                   "ray_cast_ms": _rate(lambda: caster.point_cloud(u.data, rng), seconds),
                   "ray_cast_brute_force_ms": _rate(lambda: caster.cast_all(u.data), seconds)}
            if egl_error is None:
                try:
                    renderer = DepthRenderer(u.model, cams, u._object_geoms)
                    row["egl_render_ms"] = _rate(lambda: renderer.points(u.data), seconds)
                    row["egl_points"] = int(len(renderer.points(u.data)))
                    row["ray_points"] = caster.point_cloud(u.data, rng).hits
                    renderer.close()
                except Exception as err:  # no GL context on this machine
                    egl_error = f"{type(err).__name__}: {err} (MUJOCO_GL={os.environ.get('MUJOCO_GL')})"
            if egl_error is not None:
                row["egl_render_ms"] = None
                row["egl_error"] = egl_error
            rows.append(row)
    env.close()
    return rows


def format_table(rows: list[dict[str, Any]]) -> str:
    head = f"{'cams':>5}{'res':>5}{'rays':>7}{'raycast ms':>12}{'brute ms':>10}{'EGL ms':>9}{'x':>7}{'pts ray/EGL':>13}"
    lines = [head, "-" * len(head)]
    for r in rows:
        egl = r["egl_render_ms"]
        lines.append(f"{r['cameras']:>5}{r['resolution']:>5}{r['rays']:>7}{r['ray_cast_ms']:>12.3f}"
                     f"{r['ray_cast_brute_force_ms']:>10.3f}" + (f"{egl:>9.2f}{egl / r['ray_cast_ms']:>7.1f}"
                                                                 f"{r['ray_points']:>7}/{r['egl_points']:<5}"
                                                                 if egl is not None else f"{'-':>9}"))
    if rows and rows[0].get("egl_error"):
        lines.append(f"EGL rendering unavailable: {rows[0]['egl_error']}")
    lines.append("(one scene state, CubePick-Gripper mid-grasp; raycast = the env's sensor, cloud of 512 points; "
                 "x = EGL / raycast)")
    return "\n".join(lines)
