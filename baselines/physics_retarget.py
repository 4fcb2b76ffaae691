"""``physics_retarget``: retargeted trajectories refined in simulation, then BC (in the manner of SPIDER).

Each source episode is retargeted kinematically (:mod:`kite_baselines.retarget`), then
refined by sampling-based optimisation in a sandboxed copy of the target's task (same
seed, so the same scene): ``ITERATIONS`` rounds of ``SAMPLES`` perturbed joint-target
trajectories around the best so far (smooth noise: Gaussian at knots every ``KNOT_STEPS``
frames, linearly interpolated; its scale shrinks by ``SHRINK`` each round), each rolled
out open loop; the best-scoring trajectory is kept, and the search stops as soon as the
kept trajectory succeeds. Score (:func:`score`):
``SUCCESS_BONUS`` if the task succeeds, minus the tracking error of the source's object
motion: every numeric task-state key the env reports (object position, pump travel, key
travel...), each error normalised by the source's own spread of that key, averaged.

The closed-loop BC policy (:mod:`kite_baselines.bc`, target ``qpos``) is then trained on
the refined rollouts that succeed (on all refined rollouts when fewer than
``MIN_SUCCESSES`` do). Privileged only in training (the sandbox reads the simulator's
task state); the deployed policy reads what ``retarget`` reads.

Train: ``kite-baselines train physics_retarget --task CubePick --source Gripper --target AllegroHand``.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np
from tqdm import tqdm

from kite_baselines import bc
from kite_baselines.retarget import Rollout, replay, retargeted

SAMPLES = 8
ITERATIONS = 3
KNOT_STEPS = 8
SHRINK = 0.6
SUCCESS_BONUS = 10.0
MIN_SUCCESSES = 10
NOISE_WRIST_TRANSLATION = 0.01  # m
NOISE_WRIST_ROTATION = 0.08  # rad
NOISE_HAND = 0.1  # share of each hand joint's range


def score(rollout: Rollout, source_state: dict[str, np.ndarray]) -> float:
    """``SUCCESS_BONUS`` * success - mean normalised tracking error of the task state."""
    errors = []
    for key, reference in source_state.items():
        if key not in rollout.state:
            continue
        achieved = rollout.state[key]
        t = min(len(achieved), len(reference))
        spread = float(np.std(reference)) + 1e-3
        errors.append(float(np.abs(achieved[:t] - reference[:t]).mean()) / spread)
    return SUCCESS_BONUS * rollout.success - (float(np.mean(errors)) if errors else 0.0)


def smooth_noise(rng: np.random.Generator, steps: int, scale: np.ndarray) -> np.ndarray:
    """(steps, n) noise: Gaussian knots every ``KNOT_STEPS`` frames, linearly interpolated."""
    knots = np.arange(0, steps + KNOT_STEPS, KNOT_STEPS)
    values = rng.normal(size=(len(knots), len(scale))) * scale
    t = np.arange(steps)
    return np.stack([np.interp(t, knots, values[:, j]) for j in range(len(scale))], axis=1)


@dataclass
class Refinement:
    targets: np.ndarray
    rollout: Rollout
    raw_success: bool
    raw_score: float
    best_score: float


def refine(env: gym.Env, seed: int, raw_targets: np.ndarray, source_state: dict[str, np.ndarray],
           rng: np.random.Generator, samples: int = SAMPLES, iterations: int = ITERATIONS) -> Refinement:
    """Refine one retargeted trajectory in ``env`` (the sandbox) by sampling (module docstring)."""
    embodiment = env.unwrapped.embodiment
    lo, hi = embodiment.joint_limits.T
    scale = np.concatenate([np.full(3, NOISE_WRIST_TRANSLATION), np.full(3, NOISE_WRIST_ROTATION),
                            NOISE_HAND * (hi[6:] - lo[6:])])
    best = raw_targets
    best_rollout = replay(env, seed, best)
    raw_success, best_score = best_rollout.success, score(best_rollout, source_state)
    raw_score = best_score
    for _ in range(iterations):
        if best_rollout.success:
            break  # it succeeds: nothing left to buy with more rollouts
        for _ in range(samples):
            trial = embodiment.clip(best + smooth_noise(rng, len(best), scale))
            rollout = replay(env, seed, trial)
            value = score(rollout, source_state)
            if value > best_score:
                best, best_rollout, best_score = trial, rollout, value
        scale = scale * SHRINK
    return Refinement(best, best_rollout, raw_success, raw_score, best_score)


def refined_frames(task: str, source: str, target: str, demos: int, seed: int = 0, progress: bool = True
                   ) -> tuple[bc.Frames, dict[str, Any]]:
    """Retarget (:func:`kite_baselines.retarget.retargeted`, cached), refine and keep
    ``demos`` source episodes: BC frames and figures."""
    episodes = retargeted(task, source, target, demos, progress)
    env = gym.make(f"KITE/{task}-{target}-v0")
    rng = np.random.default_rng(seed)
    kept, everything, raw_ok, refined_ok = [], [], 0, 0
    start = time.perf_counter()
    for i, episode in enumerate(tqdm(episodes, desc=f"physics_retarget {task} {source}->{target}",
                                     disable=not progress)):
        result = refine(env, episode.seed, episode.targets, episode.source_state, rng)
        result.rollout.frames.episode[:] = i
        everything.append(result.rollout.frames)
        raw_ok += result.raw_success
        if result.rollout.success:
            refined_ok += 1
            kept.append(result.rollout.frames)
    env.close()
    parts = kept if len(kept) >= MIN_SUCCESSES else everything
    figures = {"episodes": len(episodes), "raw_replay_success": raw_ok / max(1, len(episodes)),
               "refined_replay_success": refined_ok / max(1, len(episodes)), "trained_on": len(parts),
               "seconds": round(time.perf_counter() - start, 1)}
    return bc.Frames.concat(parts), figures


def checkpoint_name(task: str, source: str, target: Any) -> str:
    return bc.target_checkpoint_name("physics_retarget", task, source, target)


def train(task: str, source: str, target: str, demos: int = 100, steps: int = 2000, seed: int = 0,
          progress: bool = True, **recipe: Any) -> tuple[bc.Training, dict[str, Any]]:
    """Retarget, refine in simulation, and fit the target-space BC policy (``recipe``:
    :func:`bc.train`'s options)."""
    frames, figures = refined_frames(task, source, target, demos, seed, progress)
    print(f"refined {figures['episodes']} episodes in {figures['seconds']:.0f} s: open-loop success "
          f"{100 * figures['raw_replay_success']:.0f} % raw -> {100 * figures['refined_replay_success']:.0f} % refined; "
          f"BC on {figures['trained_on']} episodes")
    return bc.train(frames, steps=steps, seed=seed, progress=progress,
                    desc=f"physics_retarget {task} {source}->{target}", **recipe), figures


class PhysicsRetargetAgent(bc.TargetSpaceAgent):
    """``physics_retarget``'s agent: its BC policy for (task, source, this env's robot)."""

    name = "physics_retarget"
