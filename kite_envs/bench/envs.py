"""Environment step throughput against the raw-physics ceiling of the same scene.

For each env id, scripted-expert episodes are run (so the physics has real contacts);
only ``env.step`` is timed (full step: rate limit, 25 physics steps, point cloud,
contacts, task evaluation, observation). The servo targets of every step are recorded
and replayed on the same compiled model with bare ``mj_step(model, data, nstep=25)``:
that is the raw-physics ceiling, in control steps per second. Component costs are
measured on the recorded states: point cloud (ray casting + resampling), contact
extraction, ``mj_fwdPosition``; the rest of a step is Python overhead.
"""

from __future__ import annotations

import time
from typing import Any

import gymnasium as gym
import mujoco
import numpy as np

import kite_envs
from kite_envs import embodiments
from kite_envs.env import SUBSTEPS
from kite_envs.sensing import RayCaster


class StepRecorder:
    """Times ``env.step`` calls and keeps, per step, the physics state before it and the
    servo targets after it, so the same physics can be replayed bare on the same model."""

    SPEC = mujoco.mjtState.mjSTATE_FULLPHYSICS

    def __init__(self, model: mujoco.MjModel, data: mujoco.MjData) -> None:
        self.model, self.data = model, data
        self.step_seconds = 0.0
        self.starts: list[np.ndarray] = []
        self.ctrls: list[np.ndarray] = []
        self._buffer = np.empty(mujoco.mj_stateSize(model, self.SPEC))

    def step(self, env: gym.Env, action: Any) -> tuple:
        mujoco.mj_getState(self.model, self.data, self._buffer, self.SPEC)
        self.starts.append(self._buffer.copy())
        tic = time.perf_counter()
        result = env.step(action)
        self.step_seconds += time.perf_counter() - tic
        self.ctrls.append(self.data.ctrl.copy())
        return result

    def replay(self, fn: Any) -> float:
        """Seconds ``fn(model, data)`` takes summed over the recorded steps (state restored each time)."""
        data = mujoco.MjData(self.model)
        total = 0.0
        for start, ctrl in zip(self.starts, self.ctrls):
            mujoco.mj_setState(self.model, data, start, self.SPEC)
            data.ctrl[:] = ctrl
            tic = time.perf_counter()
            fn(self.model, data)
            total += time.perf_counter() - tic
        return total


def ray_casting_seconds(caster: RayCaster, data: mujoco.MjData) -> tuple[float, int, int]:
    """(seconds spent inside ``mj_multiRay``, rays cast, rays whose first hit is an object)
    for exactly the calls the env's sensor makes in this state: the sensor's C floor,
    what is left of the point cloud with no Python around it."""
    total, cast, hits = 0.0, 0, 0
    scene = caster.rays
    target = scene.pose(data)
    for k, dirs, rays, cutoff in caster.ray_plan(data):
        geomid, dist = np.empty(len(rays), np.int32), np.empty(len(rays))
        tic = time.perf_counter()
        mujoco.mj_multiRay(scene.model, target, caster._origins[k], dirs, scene.groups, 1, -1, geomid, dist, None,
                           len(rays), cutoff)
        total += time.perf_counter() - tic
        cast += len(rays)
        hits += int(caster._ray_is_object[geomid].sum())
    return total, cast, hits


def measure(env_id: str, episodes: int = 2, seed: int = 0, **env_kwargs: Any) -> dict[str, Any]:
    """Figures for one env id (``env_kwargs`` go to ``gym.make``)."""
    env = gym.make(env_id, **env_kwargs)
    u = env.unwrapped
    expert = kite_envs.make_expert(env)
    recorder = StepRecorder(u.model, u.data)
    for episode in range(episodes):
        obs, _ = env.reset(seed=seed + episode)
        expert.reset()
        done = False
        while not done:
            obs, _, terminated, truncated, _ = recorder.step(env, expert.act(obs))
            done = terminated or truncated
    steps, step_time = len(recorder.starts), recorder.step_seconds
    physics = recorder.replay(lambda m, d: mujoco.mj_step(m, d, nstep=u.substeps))
    fwd = recorder.replay(mujoco.mj_fwdPosition)
    rng = np.random.default_rng(0)
    cloud = recorder.replay(lambda m, d: (mujoco.mj_fwdPosition(m, d), u.caster.point_cloud(d, rng))) - fwd
    contacts = recorder.replay(lambda m, d: (mujoco.mj_fwdPosition(m, d), u.contacts.extract(d))) - fwd
    ray_time, rays_cast, object_hits = [0.0], [0], [0]

    def cast_rays(m: mujoco.MjModel, d: mujoco.MjData) -> None:
        mujoco.mj_fwdPosition(m, d)
        seconds, cast, hits = ray_casting_seconds(u.caster, d)
        ray_time[0] += seconds
        rays_cast[0] += cast
        object_hits[0] += hits

    recorder.replay(cast_rays)
    env.close()
    per = lambda total: 1e3 * total / steps  # noqa: E731  (ms per step)
    other = step_time - physics - fwd - cloud - contacts
    return {
        "env_id": env_id, "steps": steps,
        "env_steps_per_s": steps / step_time,
        "raw_physics_steps_per_s": steps / physics,
        "ratio": physics / step_time,
        "ms_per_step": {"total": per(step_time), "physics": per(physics), "fwd_position": per(fwd),
                        "point_cloud": per(cloud), "contacts": per(contacts), "python_other": per(other),
                        "ray_casting_c": per(ray_time[0])},
        # the ratio if every line of Python cost nothing: physics and the sensor's ray casting only
        "ratio_ceiling_with_sensor": physics / (physics + fwd + ray_time[0]),
        "rays_per_step": int(sum(c.width * c.height for c in u.cameras)),
        "rays_cast_per_step": rays_cast[0] / steps,  # after the sensor's culling (see kite_envs.sensing)
        "object_hits_per_step": object_hits[0] / steps,
        "num_points": u.caster.num_points,
    }


def run(quick: bool = False) -> dict[str, dict[str, Any]]:
    """``{env_id: figures}`` for the 15 built-in envs."""
    ids = [f"KITE/{t}-{e}-v0" for t in kite_envs.TASKS for e in embodiments.names()]
    return {i: measure(i, episodes=1 if quick else 3) for i in ids}


def format_table(results: dict[str, dict[str, Any]]) -> str:
    rows = list(results.values())
    head = (f"{'env id':<34}{'env st/s':>9}{'raw st/s':>9}{'ratio':>7} | ms/step: {'phys':>6}{'fwd':>6}"
            f"{'cloud':>7}{'cont':>6}{'other':>7} | {'rays':>5}{'cast':>6}{'hits':>5}{'ceil':>6}")
    lines = [head, "-" * len(head)]
    for r in rows:
        ms = r["ms_per_step"]
        lines.append(f"{r['env_id']:<34}{r['env_steps_per_s']:>9.0f}{r['raw_physics_steps_per_s']:>9.0f}"
                     f"{r['ratio']:>7.2f} |          {ms['physics']:>6.2f}{ms['fwd_position']:>6.2f}"
                     f"{ms['point_cloud']:>7.2f}{ms['contacts']:>6.2f}{ms['python_other']:>7.2f} | "
                     f"{ms['ray_casting_c']:>5.2f}{r['rays_cast_per_step']:>6.0f}{r['object_hits_per_step']:>5.0f}"
                     f"{r['ratio_ceiling_with_sensor']:>6.2f}")
    lines.append(f"(expert episodes; {SUBSTEPS} physics steps per env step; point clouds on: "
                 f"{rows[0]['rays_per_step']} pixels -> {rows[0]['num_points']} points; ratio = env / raw physics;")
    lines.append(" cloud includes rays = time inside mj_multiRay alone, for the cast rays per step (after culling) "
                 "of which hits reach an object;")
    lines.append(" ceil = phys / (phys + fwd + rays), the ratio if all Python were free)")
    return "\n".join(lines)
