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


def run(quick: bool = False, env_id: str = ENV_ID) -> dict[str, Any]:
    steps = 100 if quick else 400
    # fixed-size contact arrays in info, so the vector env can stack them
    single = gym.make(env_id, max_contacts=32)
    one = _steps_per_s(single, 1, steps)
    single.close()
    vec = gym.vector.AsyncVectorEnv([lambda: gym.make(env_id, max_contacts=32)] * 2)
    two = _steps_per_s(vec, 2, steps)
    vec.close()
    ceiling = _independent_processes(env_id, steps)
    return {"env_id": env_id, "single_env_steps_per_s": one, "async_2_workers_steps_per_s": two,
            "speedup": two / one, "two_independent_processes_steps_per_s": ceiling,
            "machine_ceiling_speedup": ceiling / one, "steps_per_worker": steps}


def format_table(result: dict[str, Any]) -> str:
    return (f"{result['env_id']}: 1 env {result['single_env_steps_per_s']:.0f} steps/s, "
            f"AsyncVectorEnv x2 {result['async_2_workers_steps_per_s']:.0f} steps/s -> "
            f"{result['speedup']:.2f}x; two independent processes {result['two_independent_processes_steps_per_s']:.0f} "
            f"steps/s -> {result['machine_ceiling_speedup']:.2f}x, this machine's ceiling "
            f"(random targets, {result['steps_per_worker']} steps per worker)")
