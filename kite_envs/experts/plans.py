"""Waypoint plans, their timing, and candidate plans verified in a private sandbox.

A skill (grasp, hold-and-press) proposes candidate solutions at a canonical object pose,
best first. :func:`verified` tries them in a sandbox copy of the task (a private env of
the same task and embodiment, on the episodes of :data:`SANDBOX_SEEDS`, far from any
evaluation or demonstration seed) and keeps the first that succeeds in all of them. The result is cached for the process and on disk (JSON, never
pickled), keyed by the robot's model and the scene's physics (hashes of their compiled
models), the task, the skill's shape parameters and :data:`PLANNER_VERSION`: a later process, worker or evaluation cell with
the same robot skips the search and gets the very same plan. The disk cache lives in
``$KITE_CACHE_DIR/expert-plans`` (default ``~/.cache/kite-suite/expert-plans``); delete it
to plan afresh. The package ships the plans of the built-in robots (:data:`SHIPPED_DIR`),
looked up after the user's cache. When no candidate succeeds in all, the one that succeeded most often (the
best by IK residual among equals) is used and a warning names robot and task (or, with
``strict``, :class:`PlanningError` is raised). What a skill measures about its verified
plan in the sandbox (the hold's clear turns, :func:`measured`) is cached the same way.
"""

from __future__ import annotations

import hashlib
import json
import os
import warnings
from dataclasses import dataclass, fields
from functools import lru_cache
from pathlib import Path
from typing import Any, Callable, Iterable, TypeVar

import mujoco
import numpy as np

from kite_envs.embodiments.base import Embodiment

PLANNING_SEED = 2**31 - 1  # sandbox episodes only; evaluation seeds never reach it
#: The sandbox episodes a candidate is tried on: it must succeed in all of them (a plan that
#: works for one placement of the object by luck is not kept).
SANDBOX_SEEDS = tuple(PLANNING_SEED - k for k in range(5))
#: Bump when a skill's search changes, so cached plans of older searches are not reused.
PLANNER_VERSION = 3
#: Skills whose search changed since :data:`PLANNER_VERSION` (their cached plans carry this version).
SKILL_VERSIONS = {"hold_turns": 1}
#: Verified plans of the built-in robots, shipped with the package (``scripts/ship_expert_plans.py``
#: writes them); a robot whose model changed has another fingerprint and is planned afresh.
SHIPPED_DIR = Path(__file__).with_name("expert-plans")
T = TypeVar("T")


class PlanningError(RuntimeError):
    """No candidate plan of a skill succeeded in the expert's sandbox (``strict`` experts)."""


class PlanningWarning(UserWarning):
    """No candidate plan of a skill succeeded in the sandbox; an unverified one is used."""


@dataclass
class Waypoint:
    """Joint targets ``q`` (n,), held ``settle`` control steps after the rate-limited
    targets reach them."""

    q: np.ndarray
    settle: int


Plan = list[tuple[np.ndarray, int, np.ndarray, int]]  # (targets, steps in all, previous targets, moving steps)


def timed(waypoints: list[Waypoint], start: np.ndarray, max_delta: np.ndarray) -> Plan:
    """Each waypoint lasts as long as the rate limit needs to reach it, plus its settle time."""
    plan, previous = [], start
    for wp in waypoints:
        move = int(np.ceil(np.max(np.abs(wp.q - previous) / max_delta)))
        plan.append((wp.q, move + wp.settle, previous, move))
        previous = wp.q
    return plan


def target_at(plan: Plan, step: int) -> np.ndarray:
    """The joint targets at control step ``step``: on the way to a waypoint, a point of the
    straight joint-space line from the previous one (all joints arrive together, so the
    hand sweeps no wider than the line between two checked poses), then the waypoint."""
    elapsed = 0
    for q, steps, previous, move in plan:
        if step < elapsed + steps:
            k = step - elapsed + 1
            return q if k >= move else previous + (q - previous) * (k / move)
        elapsed += steps
    return plan[-1][0]


def rollout(env: Any, plan: Plan, horizon: int) -> bool:
    """Run ``plan`` in ``env`` (just reset); True on success."""
    for t in range(horizon):
        _, _, terminated, truncated, info = env.step(env.embodiment.clip(target_at(plan, t)))
        if info["is_success"]:
            return True
        if terminated or truncated:
            return False
    return False


# ----------------------------------------------------------------------------- caches
def cache_dir() -> Path:
    """Folder of the expert's on-disk plan cache."""
    root = os.environ.get("KITE_CACHE_DIR") or os.path.join(
        os.environ.get("XDG_CACHE_HOME") or os.path.expanduser("~/.cache"), "kite-suite")
    return Path(root) / "expert-plans"


_MODEL_FIELDS = ("body_parentid", "body_pos", "body_quat", "body_mass", "body_inertia", "body_ipos", "body_iquat",
                 "jnt_type", "jnt_axis", "jnt_pos", "jnt_range", "dof_damping", "dof_armature", "geom_type",
                 "geom_size", "geom_pos", "geom_quat", "geom_bodyid", "geom_contype", "geom_conaffinity",
                 "geom_friction", "actuator_gainprm", "actuator_biasprm", "actuator_forcerange", "actuator_ctrlrange",
                 "eq_type", "eq_obj1id", "eq_obj2id", "eq_data", "exclude_signature", "mesh_vert")


_SCENE_FIELDS = ("geom_type", "geom_size", "geom_friction", "geom_solref", "geom_solimp", "geom_margin", "geom_gap",
                 "geom_priority", "body_mass", "jnt_type", "jnt_range", "jnt_stiffness", "qpos_spring",
                 "jnt_solref", "jnt_solimp", "dof_damping", "dof_armature", "opt.timestep", "opt.impratio")


def _digest(model: mujoco.MjModel, fields: tuple[str, ...]) -> str:
    digest = hashlib.sha256()
    for field in fields:
        value = model
        for part in field.split("."):
            value = getattr(value, part)
        digest.update(np.ascontiguousarray(np.round(np.asarray(value, dtype=np.float64), 9)).tobytes())
    return digest.hexdigest()[:16]


@lru_cache(maxsize=None)
def robot_fingerprint(embodiment: Embodiment) -> str:
    """Short hash of the robot's compiled model (kinematics, geometry, dynamics, actuators):
    plans are reused only for the same robot, wherever its files were installed."""
    return _digest(embodiment.model, _MODEL_FIELDS)


def scene_fingerprint(model: mujoco.MjModel) -> str:
    """Short hash of what a scene's physics does that no reset changes (shapes, masses,
    contact and joint parameters): a plan verified under other physics is not reused."""
    return _digest(model, _SCENE_FIELDS)


_VERIFIED: dict[tuple, Any] = {}


def clear_plan_caches() -> None:
    """Forget the process's verified plans and postures, so the next expert starts as in a
    fresh process (reading the disk cache and the shipped plans, else searching)."""
    from kite_envs.experts import grasp, hold_press, postures

    _VERIFIED.clear()
    robot_fingerprint.cache_clear()
    postures.hand_postures.cache_clear()
    postures.press_posture.cache_clear()
    grasp.pinch_candidates.cache_clear()
    grasp.tripod_candidates.cache_clear()
    hold_press.hold_press_candidates.cache_clear()
    hold_press._screen.cache_clear()


def _to_json(candidate: Any) -> dict[str, Any]:
    out = {}
    for f in fields(candidate):
        value = getattr(candidate, f.name)
        out[f.name] = value.tolist() if isinstance(value, np.ndarray) else value
    return out


def _from_json(cls: type[T], data: dict[str, Any]) -> T:
    """A candidate back from :func:`_to_json`: lists become float arrays, except ``links``
    (the template clusters a candidate uses), a tuple of ints."""
    kwargs = {}
    for f in fields(cls):  # type: ignore[arg-type]
        value = data[f.name]
        if f.name == "links":
            value = tuple(int(v) for v in value)
        elif isinstance(value, list):
            value = np.asarray(value, dtype=np.float64)
        kwargs[f.name] = value
    return cls(**kwargs)  # type: ignore[call-arg]


def _unverified(embodiment: Embodiment, task: str, skill: str, candidates: int, wins: int, strict: bool) -> None:
    message = (f"scripted expert: none of the {candidates} {skill} candidates for {embodiment.name} on {task} "
               f"succeeded in all {len(SANDBOX_SEEDS)} planning-sandbox episodes; using the one that succeeded in "
               f"{wins}")
    if strict:
        raise PlanningError(message)
    warnings.warn(message, PlanningWarning, stacklevel=4)


def _cache_name(env: Any, skill: str, shape: tuple[float, ...]) -> str:
    embodiment: Embodiment = env.embodiment
    shape_hash = hashlib.sha256(json.dumps([round(float(v), 9) for v in shape]).encode()).hexdigest()[:12]
    version = SKILL_VERSIONS.get(skill, PLANNER_VERSION)
    return (f"{embodiment.name}-{robot_fingerprint(embodiment)}-{env.task.name}-{scene_fingerprint(env.model)}-{skill}-"
            f"{shape_hash}-v{version}.json")


def _load_record(name: str, use_disk: bool) -> dict[str, Any] | None:
    """The cached record ``name`` from the user's cache, else the shipped plans; None if
    neither has a readable one (a damaged file is planned again and overwritten)."""
    for folder in (cache_dir(), SHIPPED_DIR) if use_disk else ():
        try:
            record = json.loads((folder / name).read_text())
        except (OSError, ValueError):
            continue
        if isinstance(record, dict) and "candidate" in record:
            return record
    return None


def _store_record(name: str, record: dict[str, Any]) -> None:
    try:
        path = cache_dir() / name
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(f".{os.getpid()}.tmp")
        tmp.write_text(json.dumps(record))
        os.replace(tmp, path)  # atomic: parallel workers never read half a file
    except OSError:
        pass  # a read-only home: keep the plan for this process only


def sandbox_env(env: Any) -> Any:
    """A private env of ``env``'s task and robot for planning (a coarse camera: the expert
    never looks)."""
    from kite_envs.env import KiteEnv

    return KiteEnv(type(env.task)(), env.embodiment, num_points=16, camera_resolution=8)


def verified(env: Any, skill: str, shape: tuple[float, ...], kind: type[T], candidates: Callable[[], Iterable[T]],
             plan: Callable[[Any, T], list[Waypoint]], use_disk: bool = True, strict: bool = False) -> T:
    """The first of ``candidates()`` (instances of the dataclass ``kind``) whose
    ``plan(sandbox_env, candidate)`` succeeds in every sandbox episode (see the module
    docstring); cached per (robot, task, skill, shape) in the process, on disk and in the
    plans shipped with the package."""
    embodiment: Embodiment = env.embodiment
    task = env.task.name
    key = (embodiment, task, skill, shape)  # the object itself: an id could be reused
    if key in _VERIFIED:
        return _VERIFIED[key]
    name = _cache_name(env, skill, shape)
    record = _load_record(name, use_disk)
    if record is not None:
        try:
            chosen = _from_json(kind, record["candidate"])
        except (KeyError, TypeError, ValueError):
            record = None  # a damaged cache file: plan again (and overwrite it)
    if record is not None:
        if not record.get("verified", True):
            _unverified(embodiment, task, skill, record.get("candidates", 0), record.get("wins", 0), strict)
        _VERIFIED[key] = chosen
        return chosen
    sandbox = sandbox_env(env)
    chosen, best, success, tried_candidates = None, -1, False, 0
    for candidate in candidates():  # may be lazy: later candidates are searched only if needed
        tried_candidates += 1
        chosen = candidate if chosen is None else chosen
        wins = 0
        for tried, seed in enumerate(SANDBOX_SEEDS, start=1):
            wins += succeeds(sandbox, seed, lambda: plan(sandbox, candidate))
            if wins < tried:  # one lost: this candidate cannot win them all
                break
        if wins > best:
            chosen, best = candidate, wins
        if wins == len(SANDBOX_SEEDS):
            success = True
            break
    sandbox.close()
    if chosen is None:
        raise PlanningError(f"scripted expert: the {skill} skill found no candidate at all for {embodiment.name}")
    _VERIFIED[key] = chosen
    if use_disk:  # unverified plans too: a later process warns again but need not search again
        _store_record(name, {"robot": embodiment.name, "task": task, "skill": skill, "shape": list(shape),
                             "verified": success, "candidates": tried_candidates, "wins": best,
                             "sandbox_episodes": len(SANDBOX_SEEDS), "candidate": _to_json(chosen)})
    if not success:
        _unverified(embodiment, task, skill, tried_candidates, best, strict)
    return chosen


def succeeds(sandbox: Any, seed: int, plan: Callable[[], list[Waypoint]]) -> bool:
    """Reset ``sandbox`` to ``seed``, run the waypoints ``plan()`` makes for that episode
    (called after the reset: they depend on the object), True on success."""
    sandbox.reset(seed=seed)
    return rollout(sandbox, timed(plan(), sandbox.target, sandbox.max_delta), sandbox.task.horizon)


def measured(env: Any, skill: str, shape: tuple[float, ...], kind: type[T], measure: Callable[[Any], T],
             use_disk: bool = True) -> T:
    """``measure(sandbox_env)`` (an instance of the dataclass ``kind``: what a skill found out
    about a verified plan in the sandbox), cached like :func:`verified` under ``skill``."""
    key = (env.embodiment, env.task.name, skill, shape)
    if key in _VERIFIED:
        return _VERIFIED[key]
    name = _cache_name(env, skill, shape)
    record = _load_record(name, use_disk)
    result = None
    if record is not None:
        try:
            result = _from_json(kind, record["candidate"])
        except (KeyError, TypeError, ValueError):
            result = None
    if result is None:
        sandbox = sandbox_env(env)
        try:
            result = measure(sandbox)
        finally:
            sandbox.close()
        if use_disk:
            _store_record(name, {"robot": env.embodiment.name, "task": env.task.name, "skill": skill,
                                 "shape": list(shape), "verified": True, "candidate": _to_json(result)})
    _VERIFIED[key] = result
    return result
