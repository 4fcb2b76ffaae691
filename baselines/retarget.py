"""``retarget``: kinematic retargeting of the source's demonstrations to the target, then BC.

In the manner of dex-retargeting's position retargeting: per frame, an optimisation over
the target's joints that puts the target's keypoints where the source's corresponding
keypoints are; the retargeted joint targets are replayed in the target's env (same
seed, so the same scene) and a closed-loop BC policy (:mod:`kite_baselines.bc`: cloud +
target ``qpos`` -> target joint targets) is trained on what the target saw and did.

**Keypoints**: the mean template point of each distal link (a fingertip, a jaw's pad, a
stick's tip), at the source's *commanded* joint targets of the frame (so a squeeze past
the object's surface is retargeted as a squeeze).

**Correspondence** (:func:`correspondence`, computed from each robot's model alone, so
an imported robot gets one too): in the open rest pose, the *thumb* is the distal link
farthest from the mean of the others; the *fingers* are the other distal links that a
hand joint moves, ordered by distance from the thumb (index first); a *tool* is a distal
link that no hand joint moves (the composite's stick). Target thumb <- source thumb;
target finger i <- source finger i (the source's last finger when it has fewer);
target tool <- the source's pressing link (the face of its press posture,
:func:`kite_envs.experts.postures.press_posture`). Several target links sharing one
source keypoint keep their own spread: each aims at the keypoint plus its offset from
its group's mean in the target's closed posture.

**Optimisation**: damped least squares on batched FK (:func:`kite_envs.experts.ik.dls_ik`)
over all target joints, from the previous frame's solution (temporal smoothing), with a
prior that keeps the wrist near the source's wrist turned into the target's hand frame
(the rotation that best maps the target's thumb, fingers and approach axis onto the
source's, Kabsch) and the hand near the previous frame.

Train: ``kite-baselines train retarget --task CubePick --source Gripper --target AllegroHand``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from tqdm import tqdm

import kite_envs
from kite_baselines import bc
from kite_envs.embodiments.base import Embodiment
from kite_envs.experts.ik import dls_ik, wrist_angles, wrist_rotation
from kite_envs.experts.postures import cluster_means, hand_postures, press_posture

IK_ITERS = 20  # per frame, warm-started from the previous frame
WRIST_PRIOR = (0.3, 0.3, 0.3, 0.03, 0.03, 0.03)  # residual weight (m of keypoint error per m, per rad) off the aligned source wrist
HAND_PRIOR = 0.001  # residual weight (m per rad) off the previous frame's hand joints
HOLD_STEPS = 20  # after the source's last frame the replay holds the last target this many steps
PRESS_CLEAR_RADIUS = 0.012  # m: the press posture whose face names the source's pressing link
RETARGET_VERSION = "1"  # of the retargeting above; part of the cache key


@dataclass(frozen=True)
class Roles:
    """Distal links of one robot by role (indices into ``hand_postures(e).clusters``)."""

    thumb: int
    fingers: tuple[int, ...]
    tools: tuple[int, ...]
    press: int  # the link of the press posture's face


@lru_cache(maxsize=None)
def roles(embodiment: Embodiment) -> Roles:
    """The roles of :func:`correspondence` (module docstring), from the model alone."""
    posture = hand_postures(embodiment)
    clusters = posture.clusters
    points = embodiment.fk(posture.open[None])[0][0]
    means = cluster_means(points[None], clusters)[0]
    far = [np.linalg.norm(means[i] - np.delete(means, i, axis=0).mean(axis=0)) if len(means) > 1 else 0.0
           for i in range(len(means))]
    thumb = int(np.argmax(far))
    moved = [bool(embodiment.joint_mask(c)[6:].any()) for c in clusters]
    others = sorted((i for i in range(len(clusters)) if i != thumb),
                    key=lambda i: np.linalg.norm(means[i] - means[thumb]))
    fingers = tuple(i for i in others if moved[i]) or tuple(others)
    tools = tuple(i for i in others if not moved[i] and i not in fingers)
    face = press_posture(embodiment, PRESS_CLEAR_RADIUS).face
    face_body = np.bincount(embodiment.template.body_ids[face]).argmax()
    press = next((i for i, c in enumerate(clusters) if embodiment.template.body_ids[c[0]] == face_body),
                 fingers[0] if fingers else thumb)
    return Roles(thumb, fingers, tools, int(press))


def correspondence(source: Embodiment, target: Embodiment) -> np.ndarray:
    """(C_target,) for each target distal link, the source distal link it follows."""
    s, t = roles(source), roles(target)
    out = np.zeros(len(hand_postures(target).clusters), dtype=np.int64)
    out[t.thumb] = s.thumb
    source_fingers = s.fingers or (s.thumb,)
    for i, link in enumerate(t.fingers):
        out[link] = source_fingers[min(i, len(source_fingers) - 1)]
    for link in t.tools:
        out[link] = s.press
    return out


@lru_cache(maxsize=None)
def _alignment(source: Embodiment, target: Embodiment) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(A, offsets, grasp-centre pair): A (3, 3) maps the target's wrist frame onto the
    source's (Kabsch over corresponding distal links in the open pose and the approach
    axes); offsets (C_t, 3) each target link's spread about its group (target wrist frame)."""
    ps, pt = hand_postures(source), hand_postures(target)
    corr = correspondence(source, target)
    open_s = cluster_means(source.fk(ps.open[None])[0], ps.clusters)[0] - ps.grasp_centre
    open_t = cluster_means(target.fk(pt.open[None])[0], pt.clusters)[0] - pt.grasp_centre

    def unit(v: np.ndarray) -> np.ndarray:
        return v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), 1e-9)

    src = np.vstack([unit(open_s[corr]), 2 * ps.approach])
    tgt = np.vstack([unit(open_t), 2 * pt.approach])
    u, _, vt = np.linalg.svd(src.T @ tgt)
    d = np.sign(np.linalg.det(u @ vt))
    rotation = u @ np.diag([1.0, 1.0, d]) @ vt  # rotation @ tgt_i ~ src_i
    closed_t = cluster_means(target.fk(pt.closed[None])[0], pt.clusters)[0]
    offsets = np.zeros_like(closed_t)
    for group in np.unique(corr):
        members = np.flatnonzero(corr == group)
        if len(members) > 1:
            offsets[members] = closed_t[members] - closed_t[members].mean(axis=0)
    return rotation, offsets, np.stack([ps.grasp_centre, pt.grasp_centre])


def aligned_wrist(q_source: np.ndarray, source: Embodiment, target: Embodiment) -> np.ndarray:
    """(6,) the target wrist whose hand frame matches the source's at ``q_source``: turned by
    A and placed so the two grasp centres coincide."""
    rotation, _, centres = _alignment(source, target)
    r_source = wrist_rotation(q_source)
    r_target = r_source @ rotation
    position = q_source[:3] + r_source @ centres[0] - r_target @ centres[1]
    return np.concatenate([position, wrist_angles(r_target)])


def retarget_trajectory(source_targets: np.ndarray, source: Embodiment, target: Embodiment,
                        iters: int = IK_ITERS) -> tuple[np.ndarray, np.ndarray]:
    """(T, n_source) source joint targets -> ((T, n_target) target joint targets, (T,) the
    keypoint residual, m RMS per link)."""
    ps, pt = hand_postures(source), hand_postures(target)
    corr = correspondence(source, target)
    rotation, offsets, _ = _alignment(source, target)
    keypoints = cluster_means(source.fk(source_targets)[0], ps.clusters)  # (T, C_s, 3)
    n = target.num_joints
    weights = np.concatenate([np.asarray(WRIST_PRIOR), np.full(n - 6, HAND_PRIOR)])
    q = np.concatenate([aligned_wrist(source_targets[0], source, target), pt.open[6:]])
    out, residuals = np.zeros((len(source_targets), n)), np.zeros(len(source_targets))
    for t, q_source in enumerate(source_targets):
        r_source = wrist_rotation(q_source)
        goals = keypoints[t, corr] + (r_source @ rotation @ offsets.T).T  # (C_t, 3)
        prior = np.concatenate([aligned_wrist(q_source, source, target), q[6:]])
        if t == 0:
            q = prior.copy()

        def residual(points: np.ndarray, normals: np.ndarray, _sel: Any) -> np.ndarray:
            return (cluster_means(points, pt.clusters) - goals).reshape(len(points), -1)

        q, norm = dls_ik(target, q, residual, lambda p, nrm: None, iters=iters, prior=prior, prior_weight=weights)
        out[t], residuals[t] = q, norm / np.sqrt(len(corr))
    return out, residuals


UNTRACKED_INFO = ("time", "is_success", "contact_points", "contact_normals", "contact_count", "contact_links")


def task_state(info: dict[str, Any]) -> dict[str, np.ndarray]:
    """The numeric task state of an env ``info`` (one step) or of a demonstration's
    ``infos`` (stacked): object position, pump travel, key travel... (what
    ``physics_retarget`` tracks), without time, success and the contact set."""
    return {k: np.asarray(v, np.float64) for k, v in info.items()
            if k not in UNTRACKED_INFO and np.issubdtype(np.asarray(v).dtype, np.number)}


@dataclass
class Rollout:
    """One open-loop replay in the target's env."""

    frames: bc.Frames
    success: bool
    state: dict[str, np.ndarray]  # the task's numeric privileged state per step (info keys)


def replay(env: gym.Env, seed: int, targets: np.ndarray, episode: int = 0,
           observe: Callable[[dict[str, Any]], None] | None = None) -> Rollout:
    """Play ``targets`` open loop from ``env.reset(seed=seed)`` (holding the last one for
    ``HOLD_STEPS``; the env may end the episode first, on success or at its time limit).
    ``observe``, if given, is called with each step's ``info`` (diagnostics)."""
    obs, info = env.reset(seed=seed)
    observations = {k: [v] for k, v in obs.items()}
    state: dict[str, list[np.ndarray]] = {}
    actions, success = [], False
    plan = np.vstack([targets, np.repeat(targets[-1:], HOLD_STEPS, axis=0)])
    for action in plan:
        obs, _, terminated, truncated, info = env.step(action.astype(np.float32))
        actions.append(action)
        for k, v in obs.items():
            observations[k].append(v)
        for k, v in task_state(info).items():
            state.setdefault(k, []).append(v)
        success = success or bool(info["is_success"])
        if observe is not None:
            observe(info)
        if terminated or truncated:
            break
    stacked = {k: np.stack(v) for k, v in observations.items()}
    return Rollout(bc.episode_frames(stacked, np.stack(actions), episode), success,
                   {k: np.stack(v) for k, v in state.items()})


@dataclass
class Retargeted:
    """One source demonstration and its kinematic retargeting to the target."""

    seed: int  # the episode's reset seed (the same scene in the target's env)
    targets: np.ndarray  # (T, n_target) retargeted joint targets
    residual: float  # m: median keypoint residual over the episode
    source_state: dict[str, np.ndarray]  # the source's task state per step (object position, ...)


def _cache_path(task: str, source: Embodiment, target: Embodiment) -> Path:
    from kite_agents import checkpoints
    from kite_envs.experts.plans import robot_fingerprint

    key = f"{task}-{source.name}-{robot_fingerprint(source)}-{target.name}-{robot_fingerprint(target)}-v{RETARGET_VERSION}"
    return checkpoints.user_dir().parent / "retargeted" / f"{key}.npz"


def retargeted(task: str, source: str, target: str, demos: int, progress: bool = True) -> list[Retargeted]:
    """The first ``demos`` source demonstrations retargeted to ``target``. Cached (plain
    arrays, ``numpy.load(allow_pickle=False)``) under ``$KITE_DATA_DIR/retargeted/``, so
    ``physics_retarget`` after ``retarget`` does not solve the same IK again."""
    from kite_envs import demos as demo_io

    source_e, target_e = kite_envs.embodiments.load(source), kite_envs.embodiments.load(target)
    path = _cache_path(task, source_e, target_e)
    dataset = demo_io.load_or_record(task, source, demos, progress=progress)
    seeds = demo_io.episode_seeds(dataset, demos)
    cached: dict[str, np.ndarray] = {}
    solved = False
    if path.exists():
        with np.load(path, allow_pickle=False) as data:
            cached = dict(data)
    out = []
    episodes = zip(dataset.iterate_episodes(), seeds)
    for i, (ep, seed) in enumerate(tqdm(list(episodes), desc=f"retarget {task} {source}->{target}",
                                        disable=not progress)):
        state = {k: v[1:] for k, v in task_state(ep.infos).items()}  # infos hold the reset frame too
        if f"{seed}/targets" in cached:
            targets, residual = cached[f"{seed}/targets"], float(cached[f"{seed}/residual"])
        else:
            targets, res = retarget_trajectory(np.asarray(ep.actions, np.float64), source_e, target_e)
            residual = float(np.median(res))
            cached[f"{seed}/targets"], cached[f"{seed}/residual"] = targets, np.asarray(residual)
            solved = True
        out.append(Retargeted(seed, targets, residual, state))
    if solved:
        path.parent.mkdir(parents=True, exist_ok=True)
        np.savez(path, **cached)
    return out


def retargeted_frames(task: str, source: str, target: str, demos: int, progress: bool = True
                      ) -> tuple[bc.Frames, dict[str, float]]:
    """Retarget ``demos`` source episodes to ``target`` and replay them: frames and figures
    (open-loop success rate of the replays, median keypoint residual in mm, seconds)."""
    import time

    start = time.perf_counter()
    episodes = retargeted(task, source, target, demos, progress)
    env = gym.make(f"KITE/{task}-{target}-v0")
    parts, successes = [], 0
    for i, episode in enumerate(episodes):
        rollout = replay(env, episode.seed, episode.targets, i)
        parts.append(rollout.frames)
        successes += rollout.success
    env.close()
    figures = {"episodes": len(episodes), "replay_success": successes / max(1, len(episodes)),
               "keypoint_residual_median_mm": float(1000 * np.median([e.residual for e in episodes])),
               "seconds": round(time.perf_counter() - start, 1)}
    return bc.Frames.concat(parts), figures


def checkpoint_name(task: str, source: str, target: Any) -> str:
    return bc.target_checkpoint_name("retarget", task, source, target)


def train(task: str, source: str, target: str, demos: int = 400, steps: int = 2000, seed: int = 0,
          progress: bool = True, **recipe: Any) -> tuple[bc.Training, dict[str, float]]:
    """Retarget, replay, and fit the target-space BC policy (``recipe``: :func:`bc.train`'s options)."""
    frames, figures = retargeted_frames(task, source, target, demos, progress)
    print(f"retargeted {figures['episodes']} episodes in {figures['seconds']:.0f} s: open-loop replay success "
          f"{100 * figures['replay_success']:.0f} %, median keypoint residual {figures['keypoint_residual_median_mm']:.1f} mm")
    return bc.train(frames, steps=steps, seed=seed, progress=progress, desc=f"retarget {task} {source}->{target}",
                    **recipe), figures


class RetargetAgent(bc.TargetSpaceAgent):
    """``retarget``'s agent: its BC policy for (task, source, this env's robot)."""

    name = "retarget"
