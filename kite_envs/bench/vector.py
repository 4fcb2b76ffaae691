"""Vector-env scaling: 2 async workers (``gymnasium.vector.AsyncVectorEnv``) against one env.

The same random joint targets (uniform within the limits, a fixed generator) drive
both; figures are environment steps per second summed over workers, and the ratio.
References measured in the same run:

- the machine's ceiling: two independent processes, each stepping one env, started
  together (no synchronisation at all);
- the lock-step ceiling: ``AsyncVectorEnv`` over a stand-in env whose ``step`` does a
  fixed amount of MuJoCo work calibrated to cost what one of our steps costs, with a
  one-number observation and an empty ``info``. Its speed-up is what gymnasium's
  lock-step workers allow on this machine for a step of this cost, whatever the env;
  the same stand-in returning a real observation and ``info`` of our env says what our
  payload (a 512-point cloud, contact arrays, task state) costs through the pipes.

Each step waits for the slower worker, so steps of varying cost lose more: the
section also reports E[max of two step times] / E[step time] from the single env's steps.
"""

from __future__ import annotations

import subprocess
import sys
import time
from typing import Any

import gymnasium as gym
import mujoco
import numpy as np

ENV_ID = "KITE/CubePick-WujiHand-v0"
_BUSY_XML = """<mujoco><option timestep="0.002"/><worldbody>
<body><freejoint/><geom type="box" size=".05 .05 .05"/></body>
<geom type="plane" size="1 1 .1"/></worldbody></mujoco>"""


class StandInEnv(gym.Env):
    """An env whose step is ``physics_steps`` steps of a falling box: same-cost work with
    a one-number observation and an empty info (the lock-step reference), or, given
    ``payload`` = (observation space, observation, info), copies of that observation and
    info every step (what our env's payload adds through the vector env's pipes)."""

    def __init__(self, physics_steps: int, num_actions: int, payload: tuple[Any, Any, dict] | None = None) -> None:
        self.physics_steps = physics_steps
        self.action_space = gym.spaces.Box(-1.0, 1.0, shape=(num_actions,), dtype=np.float32)
        self.observation_space = (payload[0] if payload else
                                  gym.spaces.Box(-np.inf, np.inf, shape=(1,), dtype=np.float64))
        self._payload = payload
        self._model = mujoco.MjModel.from_xml_string(_BUSY_XML)
        self._data = mujoco.MjData(self._model)

    def _output(self) -> tuple[Any, dict]:
        if self._payload is None:
            return self._data.qpos[2:3].copy(), {}
        _, observation, info = self._payload
        return {k: v.copy() for k, v in observation.items()}, {k: _copy(v) for k, v in info.items()}

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        mujoco.mj_resetData(self._model, self._data)
        return self._output()

    def step(self, action):
        mujoco.mj_step(self._model, self._data, nstep=self.physics_steps)
        if self._data.qpos[2] < 0.1:  # settled: drop it again so contacts keep the work steady
            mujoco.mj_resetData(self._model, self._data)
        observation, info = self._output()
        return observation, 0.0, False, False, info


def _copy(value: Any) -> Any:
    return value.copy() if isinstance(value, np.ndarray) else value


def _payload_of(env_id: str) -> tuple[Any, Any, dict]:
    """(observation space, one observation, one info) of a real step of ``env_id``."""
    env = gym.make(env_id, max_contacts=32)
    env.reset(seed=0)
    observation, _, _, _, info = env.step(env.action_space.sample())
    space = env.observation_space
    env.close()
    return space, observation, info


def _stand_in_steps_for(seconds: float, num_actions: int) -> int:
    """Physics steps of the stand-in whose ``step`` takes ``seconds`` on this machine, now
    (a rough guess, then one correction from the stand-in's measured rate)."""
    env = StandInEnv(100, num_actions)
    env.reset()
    start = time.perf_counter()
    for _ in range(20):
        env.step(None)
    guess = max(1, round(seconds / ((time.perf_counter() - start) / 2000)))
    measured = 1.0 / _steps_per_s(gym.wrappers.TimeLimit(StandInEnv(guess, num_actions), 100), 1, 100)
    return max(1, round(guess * seconds / measured))


def _make_stand_in(physics_steps: int, num_actions: int, payload: tuple[Any, Any, dict] | None = None) -> Any:
    return lambda: gym.wrappers.TimeLimit(StandInEnv(physics_steps, num_actions, payload), 100)


def _steps_per_s(env: Any, batch: int, steps: int, seed: int = 0, step_times: list[float] | None = None) -> float:
    """Env steps per second (summed over a vector env's sub-envs) under uniform random
    targets; ``step_times`` collects the seconds of each call when given."""
    rng = np.random.default_rng(seed)
    space = env.single_action_space if batch > 1 else env.action_space
    env.reset(seed=seed)
    actions = rng.uniform(space.low, space.high, size=(steps, batch, space.shape[0])).astype(np.float32)
    start = time.perf_counter()
    for k in range(steps):
        tic = time.perf_counter()
        env.step(actions[k] if batch > 1 else actions[k, 0])  # vector envs reset finished sub-envs themselves
        if step_times is not None:
            step_times.append(time.perf_counter() - tic)
    return batch * steps / (time.perf_counter() - start)


def _straggler_factor(step_times: list[float], pairs: int = 20000) -> float:
    """E[max(t1, t2)] / E[t] over random pairs of recorded step times: how much longer a
    lock-step vector env waits per step for the slower of two workers."""
    times = np.asarray(step_times)
    rng = np.random.default_rng(0)
    return float(np.maximum(rng.choice(times, pairs), rng.choice(times, pairs)).mean() / times.mean())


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


def _make_kite(env_id: str) -> Any:
    return lambda: gym.make(env_id, max_contacts=32)  # fixed-size info: vector envs stack it


def run(quick: bool = False, env_id: str = ENV_ID, rounds: int | None = None) -> dict[str, Any]:
    """Interleaved rounds; speed-ups are medians of the per-round ratios, so the machine's
    drift between rounds cancels (it drifts by 30 % or more)."""
    rounds = rounds or (3 if quick else 5)
    steps = 100 if quick else 300
    keys = ("single", "async", "independent", "stand_in_single", "stand_in_async", "payload_single",
            "payload_async")
    figures: dict[str, list[float]] = {k: [] for k in keys}
    make = _make_kite(env_id)
    step_times: list[float] = []
    payload = _payload_of(env_id)
    for _ in range(rounds):
        single = make()
        figures["single"].append(_steps_per_s(single, 1, steps, step_times=step_times))
        num_actions = single.action_space.shape[0]
        single.close()
        vec = gym.vector.AsyncVectorEnv([make] * 2)
        figures["async"].append(_steps_per_s(vec, 2, steps))
        vec.close()
        figures["independent"].append(_independent_processes(env_id, steps))
        physics_steps = _stand_in_steps_for(1.0 / figures["single"][-1], num_actions)
        for key, fn in (("stand_in", _make_stand_in(physics_steps, num_actions)),
                        ("payload", _make_stand_in(physics_steps, num_actions, payload))):
            figures[f"{key}_single"].append(_steps_per_s(fn(), 1, steps))
            vec = gym.vector.AsyncVectorEnv([fn] * 2)
            figures[f"{key}_async"].append(_steps_per_s(vec, 2, steps))
            vec.close()
    med = {k: float(np.median(v)) for k, v in figures.items()}

    def speedup(num: str, den: str) -> float:
        return float(np.median(np.divide(figures[num], figures[den])))

    return {"env_id": env_id, "single_env_steps_per_s": med["single"],
            "async_2_workers_steps_per_s": med["async"], "speedup": speedup("async", "single"),
            "two_independent_processes_steps_per_s": med["independent"],
            "machine_ceiling_speedup": speedup("independent", "single"),
            "stand_in_single_steps_per_s": med["stand_in_single"],
            "stand_in_async_2_workers_steps_per_s": med["stand_in_async"],
            "lockstep_ceiling_speedup": speedup("stand_in_async", "stand_in_single"),
            "lockstep_with_our_payload_speedup": speedup("payload_async", "payload_single"),
            "straggler_factor": _straggler_factor(step_times),
            "steps_per_worker": steps, "rounds": rounds, "all_rounds": figures}


def format_table(result: dict[str, Any]) -> str:
    return "\n".join([
        f"{result['env_id']}: 1 env {result['single_env_steps_per_s']:.0f} steps/s; AsyncVectorEnv x2 "
        f"{result['async_2_workers_steps_per_s']:.0f} steps/s -> {result['speedup']:.2f}x",
        f"references: two independent processes {result['machine_ceiling_speedup']:.2f}x (machine ceiling); "
        f"AsyncVectorEnv x2 of a same-cost stand-in env ({result['stand_in_single_steps_per_s']:.0f} steps/s alone) "
        f"{result['lockstep_ceiling_speedup']:.2f}x (lock-step ceiling); the same stand-in returning our observation "
        f"and info {result['lockstep_with_our_payload_speedup']:.2f}x",
        f"our step times vary (contacts, resets): the slower of two random steps is {result['straggler_factor']:.2f}x "
        f"the mean step, which a lock-step vector env waits for every step",
        f"(random targets, {result['steps_per_worker']} steps per worker; medians of {result['rounds']} "
        f"interleaved rounds' ratios)",
    ])
