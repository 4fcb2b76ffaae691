"""``KiteEnv``: one task, one embodiment, MuJoCo physics, point-cloud observations.

Timing: physics at 500 Hz (``TIMESTEP``), control at 20 Hz; one ``step`` = 25 physics
steps, during which the servo targets move linearly from the previous target to the new
one.

Action: ``Box(n,)`` of absolute joint-position targets in joint units (m, rad), order
``embodiment.joint_names``, bounds = joint limits. Out-of-bounds values are clipped;
each step the target may move at most ``max_delta`` per joint from the previous target
(rate limit, see :func:`rate_limits`); NaN/inf actions or a wrong shape raise
``ValueError`` and leave the state untouched.

Observation (``Dict``):
    ``point_cloud``   (N, 3) float32, world frame, m: task objects seen by the depth cameras;
    ``point_features`` (N, F) float32 flags: column 0 = a real point (0 only when nothing
                       is visible and the cloud is zero-filled), then one column per
                       task-relevant part (``task.feature_names``: target key, pump head).
                       Column 0 is 1 on repeated points too: when the cameras see M < N
                       object points, rows ``M:`` repeat rows of ``:M`` (drawn at random);
                       ``env.unwrapped.cloud_hits`` is M for the last observation, so the
                       distinct points are ``point_cloud[:min(M, N)]``;
    ``qpos``          (n,) float32, the robot's actuated joint positions (agents that must
                       not see the robot ignore it).

``info`` every step: ``contact_points`` (K, 3) and ``contact_normals`` (K, 3) on the
object surfaces (normals out of the object), ``contact_links`` (tuple of K robot link names);
with a task that counts near-touches as touching (BottlePump: links within 1 mm of the
bottle), these are included, since stiff contacts that merely rest on a surface flicker
between touching and not at the physics step;
``is_success``, the task's privileged state (``object_pos``, ``key_press``, ...), and
``unstable`` / ``failure`` (a reason string) when the episode ended that way.

Reward: ``reward_type="sparse"`` gives 1.0 on a success step, else 0; ``"dense"`` gives
the task's shaped reward in [0, 1] (see each task's docstring).

Termination: success (if ``terminate_on_success``) or task failure; ``gym.make``
adds the task's time limit (truncation). If MuJoCo reports instability the state is
rolled back to the last good one and the episode is truncated with ``info["unstable"]``.
"""

from __future__ import annotations

import copy
import math
import os
import warnings
from pathlib import Path
from typing import Any

import gymnasium as gym
import mujoco
import numpy as np
from gymnasium import spaces

from kite_envs import embodiments
from kite_envs.contacts import ContactExtractor
from kite_envs.embodiments.base import Embodiment
from kite_envs.scene import (CONTROL_DT, ROBOT_PREFIX, TIMESTEP, attach_robot, default_cameras, new_scene_spec,
                             stiffen_contacts)
from kite_envs.sensing import PointCloud, RayCaster
from kite_envs.tasks import Task, make_task

SUBSTEPS = int(round(CONTROL_DT / TIMESTEP))
_INTERPOLATION_CHUNKS = 5  # servo targets are ramped in this many pieces per step
_SETTLE_STEPS = 50  # physics steps at reset so objects come to rest on the table
HOME_CLEARANCE = 0.24  # m: lowest robot point above the table at the home pose
HOME_XY = (-0.10, 0.0)  # m
_BAD_QACC, _BAD_QPOS, _BAD_QVEL = (int(mujoco.mjtWarning.mjWARN_BADQACC), int(mujoco.mjtWarning.mjWARN_BADQPOS),
                                   int(mujoco.mjtWarning.mjWARN_BADQVEL))


def rate_limits(embodiment: Embodiment) -> np.ndarray:
    """(n,) largest change of each joint target per step: wrist 0.025 m / 0.15 rad,
    hand hinges 0.25 rad, hand slides 0.0075 m (0.5 m/s, 3 rad/s, 5 rad/s, 0.15 m/s)."""
    model = embodiment.model
    limits = []
    for i, name in enumerate(embodiment.joint_names):
        slide = int(model.jnt_type[model.joint(name).id]) == int(mujoco.mjtJoint.mjJNT_SLIDE)
        if i < 6:
            limits.append(0.025 if slide else 0.15)
        else:
            limits.append(0.0075 if slide else 0.25)
    return np.array(limits)


def home_pose(embodiment: Embodiment) -> np.ndarray:
    """(n,) start configuration: fingers at zero (clipped into range), wrist unrotated at
    ``HOME_XY`` and high enough that the lowest template point is ``HOME_CLEARANCE`` up."""
    q = embodiment.clip(np.zeros(embodiment.num_joints))
    q[:6] = 0.0
    lowest = embodiment.fk(q[None])[0][0, :, 2].min()
    q[:3] = [HOME_XY[0], HOME_XY[1], HOME_CLEARANCE - lowest]
    return embodiment.clip(q)


class KiteEnv(gym.Env):
    """A task performed by an embodiment; see the module docstring for the contract.

    Args:
        task: task name (``CubePick``, ``KeyboardPress``, ``BottlePump``) or a ``Task``.
        task_options: keyword options of the named task (e.g. ``{"num_keys": 5}`` for
            KeyboardPress: the length of the key sequence); see each task's docstring.
        embodiment: embodiment name/alias, a robot file path, or an ``Embodiment``.
        embodiment_name: name for an embodiment loaded from a file path.
        robot_options: import options for an embodiment loaded from a file path
            (``root_link``, ``package_dirs``, ``mount_rpy``, ``inertia_from_geometry``;
            see :func:`kite_envs.register_embodiment`).
        num_points: N, points per cloud.
        num_cameras: virtual depth cameras (1-4) around the table.
        camera_resolution: rays per camera side (resolution x resolution rays).
        depth_noise: std of Gaussian depth noise per ray, m.
        reward_type: ``"sparse"`` or ``"dense"``.
        terminate_on_success: end the episode on success.
        substeps: physics steps per env step (default 25 = 20 Hz control). The benchmark's
            protocol uses the default; other values exist for like-for-like speed comparisons.
        max_contacts: ``None`` (default): ``info`` contact arrays have one row per contact;
            an int K: padded/truncated to K rows (zeros, links ``""``) with
            ``info["contact_count"]``, so Gymnasium vector envs can stack them.
        render_mode: ``None``, ``"rgb_array"`` or ``"human"``.
        render_width, render_height: pixels of ``rgb_array`` frames.
    """

    metadata = {"render_modes": ["rgb_array", "human"], "render_fps": int(round(1 / CONTROL_DT))}

    def __init__(self, task: str | Task = "CubePick", embodiment: str | Path | Embodiment = "Gripper", *,
                 task_options: dict[str, Any] | None = None, embodiment_name: str | None = None,
                 robot_options: dict[str, Any] | None = None,
                 num_points: int = 512, num_cameras: int = 3,
                 camera_resolution: int = 48, depth_noise: float = 0.0, reward_type: str = "sparse",
                 terminate_on_success: bool = True, max_contacts: int | None = None, substeps: int = SUBSTEPS,
                 render_mode: str | None = None, render_width: int = 480, render_height: int = 360) -> None:
        if reward_type not in ("sparse", "dense"):
            raise ValueError(f"reward_type must be 'sparse' or 'dense', got {reward_type!r}")
        if render_mode not in (None, *self.metadata["render_modes"]):
            raise ValueError(f"render_mode must be None, 'rgb_array' or 'human', got {render_mode!r}")
        if max_contacts is not None and (not isinstance(max_contacts, int) or max_contacts < 1):
            raise ValueError(f"max_contacts must be None or a positive int, got {max_contacts!r}")
        self.max_contacts = max_contacts
        if not isinstance(substeps, int) or substeps < 1:
            raise ValueError(f"substeps must be a positive int, got {substeps!r}")
        pieces = min(_INTERPOLATION_CHUNKS, substeps)
        self._chunks = [substeps // pieces + (1 if i < substeps % pieces else 0) for i in range(pieces)]
        self.substeps = substeps
        if not isinstance(camera_resolution, int) or camera_resolution < 4:
            raise ValueError(f"camera_resolution must be an int >= 4, got {camera_resolution!r}")
        if task_options and not isinstance(task, str):
            raise ValueError("task_options apply to a task given by name; configure a Task object directly")
        self.task: Task = make_task(task, **(task_options or {})) if isinstance(task, str) else task
        if isinstance(embodiment, Embodiment):
            self.embodiment = embodiment
        else:
            self.embodiment = embodiments.load(embodiment, name=embodiment_name, **(robot_options or {}))
        refusal = self.task.refusal(self.embodiment)
        if refusal:
            raise ValueError(refusal)
        self.reward_type = reward_type
        self.terminate_on_success = terminate_on_success
        self.render_mode = render_mode
        self._render_size = (render_height, render_width)

        scene = new_scene_spec(f"{self.task.name}-{self.embodiment.name}")
        self.task.build(scene)
        attach_robot(scene, self.embodiment)
        stiffen_contacts(scene)
        self.model = scene.compile()
        self.data = mujoco.MjData(self.model)
        self.task.bind(self.model)
        self._bind_robot()

        self.cameras = default_cameras(num_cameras, camera_resolution)
        object_geoms = self.task.object_geoms(self.model)
        self._object_geoms = object_geoms
        self.caster = RayCaster(self.model, self.cameras, object_geoms,
                                [object_geoms] + self.task.feature_geoms(self.model), num_points, depth_noise)
        self._feature_revision = self.task.feature_revision
        self.contacts = ContactExtractor(self.model, self._robot_geoms, object_geoms)

        lo, hi = self.embodiment.joint_limits.T
        self.action_space = spaces.Box(lo.astype(np.float32), hi.astype(np.float32), dtype=np.float32)
        margin = 0.05  # measured joints may sit slightly past soft limits
        num_features = 1 + len(self.task.feature_names)
        self.observation_space = spaces.Dict({
            "point_cloud": spaces.Box(-2.0, 2.0, shape=(num_points, 3), dtype=np.float32),
            "point_features": spaces.Box(0.0, 1.0, shape=(num_points, num_features), dtype=np.float32),
            "qpos": spaces.Box((lo - margin).astype(np.float32), (hi + margin).astype(np.float32), dtype=np.float32),
        })
        self._qpos_low, self._qpos_high = self.observation_space["qpos"].low, self.observation_space["qpos"].high
        self._action_low, self._action_high = lo.astype(np.float64), hi.astype(np.float64)
        self._action_shape = (self.embodiment.num_joints,)
        self.max_delta = rate_limits(self.embodiment)
        self.home = home_pose(self.embodiment)
        self._target = self.home.copy()
        self._cloud_rng = np.random.default_rng(0)
        self._renderer: mujoco.Renderer | None = None
        self._viewer: Any = None
        self._state_spec = mujoco.mjtState.mjSTATE_INTEGRATION
        self._good_state = np.empty(mujoco.mj_stateSize(self.model, self._state_spec))
        # Views into MjData's fixed buffers, read every step (each attribute access makes a new view).
        self._ctrl, self._qpos, self._qvel = self.data.ctrl, self.data.qpos, self.data.qvel
        self._warning_counts = self.data.warning.number
        self._ramp = np.cumsum(self._chunks)[:, None] / substeps  # fraction of the step done after each chunk

    # ------------------------------------------------------------------ setup
    def _bind_robot(self) -> None:
        model, emb = self.model, self.embodiment
        self._act_qadr = np.array([model.jnt_qposadr[model.joint(ROBOT_PREFIX + j).id] for j in emb.joint_names])
        for i, name in enumerate(emb.joint_names):  # action i drives actuator i
            if model.joint(model.actuator_trnid[i, 0]).name != ROBOT_PREFIX + name:
                raise RuntimeError(f"scene actuator {i} does not drive {name}")
        self._robot_qadr = np.array([model.jnt_qposadr[model.joint(ROBOT_PREFIX + emb.model.joint(j).name).id]
                                     for j in range(emb.model.njnt)])
        self._robot_bodies = np.array([b for b in range(model.nbody) if model.body(b).name.startswith(ROBOT_PREFIX)])
        robot_set = set(self._robot_bodies.tolist())
        self._robot_geoms = np.array([g for g in range(model.ngeom) if int(model.geom_bodyid[g]) in robot_set])
        self._body_names = [model.body(b).name.removeprefix(ROBOT_PREFIX) for b in range(model.nbody)]

    # ------------------------------------------------------------------ API
    @property
    def robot_qpos(self) -> np.ndarray:
        """(n,) actuated joint positions, m / rad (a copy)."""
        return self.data.qpos[self._act_qadr].copy()

    @property
    def target(self) -> np.ndarray:
        """(n,) the servo targets after rate limiting (a copy)."""
        return self._target.copy()

    def point_cloud_without_robot(self, rng: np.random.Generator) -> PointCloud:
        """The object cloud the cameras would see in the current state with the robot
        removed from view (world frame, m; features as in the observation), resampled with
        ``rng``. A diagnostic for occlusion studies: the simulation and the env's own cloud
        generator are not touched, and no agent's observation contains it."""
        shown = copy.copy(self.data)
        far = np.array([0.0, 0.0, -100.0])  # below the floor, which rays never test
        shown.geom_xpos[self._robot_geoms] = far
        shown.xpos[self._robot_bodies] = far
        shown.xipos[self._robot_bodies] = far
        return self.caster.point_cloud(shown, rng)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        # Independent streams: the scene's randomisation does not depend on observation options.
        task_rng, cloud_rng = self.np_random.spawn(2)
        self._cloud_rng = cloud_rng
        mujoco.mj_resetData(self.model, self.data)
        self.data.qpos[self._robot_qadr] = self.embodiment.full_qpos(self.home)
        self.data.ctrl[: len(self.home)] = self.home
        self._target = self.home.copy()
        self.task.reset(self.model, self.data, task_rng)
        self._read_features()
        mujoco.mj_forward(self.model, self.data)
        mujoco.mj_step(self.model, self.data, nstep=_SETTLE_STEPS)
        self.data.time = 0.0
        self._save_good_state()
        mujoco.mj_fwdPosition(self.model, self.data)
        status = self._status()
        return self._observation(), self._info(status)

    def step(self, action):
        action = self._check_action(action)
        previous = self._target
        delta = np.minimum(np.maximum(action - previous, -self.max_delta), self.max_delta)
        target = previous + delta
        warnings_before = self._warning_count()
        n = len(target)
        ramp = previous + self._ramp * delta  # (chunks, n): the servo targets of each chunk
        for ctrl, nstep in zip(ramp, self._chunks):
            self._ctrl[:n] = ctrl
            mujoco.mj_step(self.model, self.data, nstep=nstep)
        self._target = target
        unstable = self._check_stability(warnings_before)
        mujoco.mj_fwdPosition(self.model, self.data)
        status = self._status()
        if self.task.feature_revision != self._feature_revision:
            self._read_features()  # e.g. the next key of a sequence
        reward = float(status.success) if self.reward_type == "sparse" else status.dense_reward
        terminated = bool((status.success and self.terminate_on_success) or status.failure)
        info = self._info(status)
        if unstable:
            info["unstable"] = unstable
        if status.failure:
            info["failure"] = status.failure_reason
        if self.render_mode == "human":
            self.render()
        return self._observation(), reward, terminated, bool(unstable), info

    def render(self):
        if self.render_mode == "rgb_array":
            if self._renderer is None:
                height, width = self._render_size
                self.model.vis.global_.offwidth = max(self.model.vis.global_.offwidth, width)
                self.model.vis.global_.offheight = max(self.model.vis.global_.offheight, height)
                self._renderer = mujoco.Renderer(self.model, height, width)
            camera = mujoco.MjvCamera()
            camera.lookat[:] = [0.0, 0.0, 0.15]
            camera.distance, camera.azimuth, camera.elevation = 0.72, 135.0, -20.0
            self._renderer.update_scene(self.data, camera)
            return self._renderer.render()
        if self.render_mode == "human":
            if not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
                # No window without a display: say so once (not at construction, so Gymnasium's
                # check_env, which makes and renders every declared mode, passes headless).
                if not getattr(self, "_warned_no_display", False):
                    self._warned_no_display = True
                    warnings.warn("render_mode='human' opens a MuJoCo viewer window and needs a display (DISPLAY is "
                                  "not set), so nothing is shown; use render_mode='rgb_array' with MUJOCO_GL=egl "
                                  "to get frames headless", RuntimeWarning, stacklevel=2)
                return None
            if self._viewer is None:
                from mujoco import viewer  # needs a display

                self._viewer = viewer.launch_passive(self.model, self.data)
            self._viewer.sync()
        return None

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
        if self._viewer is not None:
            self._viewer.close()
            self._viewer = None

    # ------------------------------------------------------------------ internals
    def _check_action(self, action: Any) -> np.ndarray:
        try:
            a = np.asarray(action, dtype=np.float64)
        except (TypeError, ValueError) as err:
            raise ValueError(f"action must be an array of {self.embodiment.num_joints} floats: {err}") from err
        if a.shape != self._action_shape:  # (Box.shape is a slow property: cached)
            raise ValueError(f"action has shape {a.shape}; expected {self._action_shape} "
                             f"(joint targets in the order of embodiment.joint_names)")
        if not np.isfinite(a).all():  # (not a.sum(): huge finite targets would warn of an overflow)
            bad = [self.embodiment.joint_names[i] for i in np.flatnonzero(~np.isfinite(a))]
            raise ValueError(f"action contains NaN or inf for joints {bad}; nothing was applied")
        return np.minimum(np.maximum(a, self._action_low), self._action_high)

    def _read_features(self) -> None:
        self.caster.set_features([self._object_geoms] + self.task.feature_geoms(self.model))
        self._feature_revision = self.task.feature_revision

    def _warning_count(self) -> int:
        counts = self._warning_counts
        return int(counts[_BAD_QACC]) + int(counts[_BAD_QPOS]) + int(counts[_BAD_QVEL])

    def _save_good_state(self) -> None:
        mujoco.mj_getState(self.model, self.data, self._good_state, self._state_spec)

    def _check_stability(self, warnings_before: int) -> str:
        # MuJoCo resets and warns on bad values found during a step; the last integration
        # of the step is only checked by the next one, hence the test of the final state.
        finite = math.isfinite(self._qpos.sum() + self._qvel.sum())
        if finite and self._warning_count() == warnings_before:
            self._save_good_state()
            return ""
        reason = ("MuJoCo reported unstable simulation (bad qpos/qvel/qacc)" if finite
                  else "non-finite simulation state")
        mujoco.mj_setState(self.model, self.data, self._good_state, self._state_spec)
        self._ctrl[: len(self._target)] = self._target
        return f"{reason} at t={self.data.time:.2f} s; state rolled back to the last good step"

    def _status(self):
        contacts = self.contacts.extract(self.data)
        self._last_contacts = contacts
        return self.task.evaluate(self.model, self.data, contacts, self._robot_bodies)

    def _observation(self) -> dict[str, np.ndarray]:
        cloud = self.caster.point_cloud(self.data, self._cloud_rng)
        self.cloud_hits = cloud.hits  # M: object hits before resampling (distinct rows: the first min(M, N))
        qpos = np.clip(self._qpos[self._act_qadr].astype(np.float32), self._qpos_low, self._qpos_high)
        return {"point_cloud": np.clip(cloud.points, -2.0, 2.0, out=cloud.points), "point_features": cloud.features,
                "qpos": qpos}

    def _info(self, status) -> dict[str, Any]:
        contacts = self._last_contacts.with_near()
        points, normals = contacts.points, contacts.normals
        names = self._body_names
        links = tuple(names[b] for b in contacts.robot_bodies.tolist())
        info: dict[str, Any] = {}
        if self.max_contacts is not None:
            k = min(len(points), self.max_contacts)
            padded = np.zeros((2, self.max_contacts, 3))
            padded[0, :k], padded[1, :k] = points[:k], normals[:k]
            points, normals = padded[0], padded[1]
            links = links[:k] + ("",) * (self.max_contacts - k)
            info["contact_count"] = k
        info.update({
            "contact_points": points,
            "contact_normals": normals,
            "contact_links": links,
            "is_success": bool(status.success),
            "time": float(self.data.time),
        })
        info.update(status.state)
        return info

