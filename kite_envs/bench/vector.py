"""Vector-env scaling: 2 async workers (``gymnasium.vector.AsyncVectorEnv``) against one env.

The same random joint targets (uniform within the limits, a fixed generator) drive
both; figures are environment steps per second summed over workers, and the ratio.
The machine's own ceiling is measured in the same run: two independent processes,
each stepping one env, started together.
"""

from __future__ import annotations

import subprocess
import sys
import time
from typing import Any

import gymnasium as gym
import numpy as np

ENV_ID = "KITE/CubePick-WujiHand-v0"


def _steps_per_s(env: Any, batch: int, steps: int, seed: int = 0) -> float:
    rng = np.random.default_rng(seed)
    space = env.single_action_space if batch > 1 else env.action_space
    env.reset(seed=seed)
    start = time.perf_counter()
    for _ in range(steps):
        action = rng.uniform(space.low, space.high, size=(batch, space.shape[0]) if batch > 1 else space.shape)
        env.step(action.astype(np.float32))  # vector envs reset finished sub-envs themselves
    return batch * steps / (time.perf_counter() - start)


_SOLO = """
import sys, gymnasium as gym, kite_envs
from kite_envs.bench.vector import _steps_per_s
env = gym.make(sys.argv[1], max_contacts=32)
print(_steps_per_s(env, 1, int(sys.argv[2])))
"""


def _independent_processes(env_id: str, steps: int, count: int = 2) -> float:
    procs = [subprocess.Popen([sys.executable, "-c", _SOLO, env_id, str(steps)], stdout=subprocess.PIPE, text=True)
             for _ in range(count)]
    return sum(float(p.communicate(timeout=600)[0].split()[-1]) for p in procs)


def run(quick: bool = False, env_id: str = ENV_ID, rounds: int = 3) -> dict[str, Any]:
    """Medians over ``rounds`` interleaved rounds (this shared machine's speed drifts)."""
    steps = 100 if quick else 300
    figures: dict[str, list[float]] = {"single": [], "async": [], "independent": []}
    make = lambda: gym.make(env_id, max_contacts=32)  # noqa: E731  (fixed-size info: vector envs stack it)
    for _ in range(rounds):
        single = make()
        figures["single"].append(_steps_per_s(single, 1, steps))
        single.close()
        vec = gym.vector.AsyncVectorEnv([make] * 2)
        figures["async"].append(_steps_per_s(vec, 2, steps))
        vec.close()
        figures["independent"].append(_independent_processes(env_id, steps))
    med = {k: float(np.median(v)) for k, v in figures.items()}
    return {"env_id": env_id, "single_env_steps_per_s": med["single"],
            "async_2_workers_steps_per_s": med["async"], "speedup": med["async"] / med["single"],
            "two_independent_processes_steps_per_s": med["independent"],
            "machine_ceiling_speedup": med["independent"] / med["single"], "steps_per_worker": steps,
            "rounds": rounds, "all_rounds": figures}


def format_table(result: dict[str, Any]) -> str:
    return (f"{result['env_id']}: 1 env {result['single_env_steps_per_s']:.0f} steps/s; "
            f"AsyncVectorEnv x2 {result['async_2_workers_steps_per_s']:.0f} steps/s -> {result['speedup']:.2f}x; two independent processes {result['two_independent_processes_steps_per_s']:.0f} "
            f"steps/s -> {result['machine_ceiling_speedup']:.2f}x, this machine's ceiling "
            f"(random targets, {result['steps_per_worker']} steps per worker, median of {result['rounds']} rounds)")
