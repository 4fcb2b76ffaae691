"""Vector-env scaling: 2 async workers (``gymnasium.vector.AsyncVectorEnv``) against one env.

The same random joint targets (uniform within the limits, a fixed generator) drive
both; figures are environment steps per second summed over workers, and the ratio.
References measured in the same run:

- the machine's ceiling: two independent processes, each stepping one env, released
  together once both have built their env and never synchronised after that (all their
  steps over the time from the first start to the last end);
- our scene's bare physics in lock-step: ``AsyncVectorEnv`` over an env that only
  writes the targets to the servos and runs ``mj_step`` x substeps on our compiled
  scene (no sensor, no contacts, no task code, empty ``info``). Nothing our env's
  Python does can make it scale better than its own physics does;
- a falling-box stand-in whose ``step`` does MuJoCo work calibrated to cost what one of
  our steps costs, with a one-number observation and an empty ``info``: what gymnasium's
  lock-step workers allow for a step of this cost and a small working set; the same
  stand-in returning a real observation and ``info`` of our env says what our payload
  (a 512-point cloud, contact arrays, task state) costs through the pipes.

Each step waits for the slower worker, so steps of varying cost lose more: the
section also reports E[max of two step times] / E[step time] from the single env's steps.

A last figure separates the workers' own speed from the cost of keeping them in step:
the mean time of ``step`` inside the workers over its mean time in a lone env (1.0 if
two lock-step workers cost nothing but pipes and waiting), for ours, the bare physics
and the falling box; and a timeline of the bare physics' lock-step steps (the send, the
later worker's start, the slower worker's step, the results), from ``StepClock`` stamps.
"""

from __future__ import annotations

import subprocess
import sys
import time
from typing import Any

import gymnasium as gym
import mujoco
import numpy as np

from kite_envs.env import SUBSTEPS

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


class PhysicsOnlyEnv(gym.Env):
    """Our scene's physics and nothing else: the compiled model of ``env_id`` after
    ``reset(seed=0)``; each step writes the action to the servos and runs bare
    ``mj_step`` x substeps (no sensor, no contacts, no task, one-number observation,
    empty info); ``reset`` restores the starting state."""

    def __init__(self, env_id: str) -> None:
        self._env = gym.make(env_id)
        self._env.reset(seed=0)
        u = self._env.unwrapped
        self._model, self._data, self._substeps = u.model, u.data, u.substeps
        self._num_joints = u.embodiment.num_joints
        self._start = np.empty(mujoco.mj_stateSize(self._model, _INTEGRATION))
        mujoco.mj_getState(self._model, self._data, self._start, _INTEGRATION)
        self.action_space = self._env.action_space
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, shape=(1,), dtype=np.float64)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        mujoco.mj_setState(self._model, self._data, self._start, _INTEGRATION)
        return self._data.qpos[:1].copy(), {}

    def step(self, action):
        self._data.ctrl[: self._num_joints] = action
        mujoco.mj_step(self._model, self._data, nstep=self._substeps)
        return self._data.qpos[:1].copy(), 0.0, False, False, {}

    def close(self) -> None:
        self._env.close()


_INTEGRATION = mujoco.mjtState.mjSTATE_INTEGRATION  # (warm start and controls too: exact replays)


def _make_physics_only(env_id: str) -> Any:
    return lambda: StepTimer(gym.wrappers.TimeLimit(PhysicsOnlyEnv(env_id), 100))


class StepTimer(gym.Wrapper):
    """Sums the seconds spent in the wrapped env's ``step`` (read from vector-env workers
    with ``vector_env.call("step_seconds")``)."""

    def __init__(self, env: gym.Env) -> None:
        super().__init__(env)
        self.step_seconds = 0.0
        self.step_calls = 0

    def step(self, action):
        tic = time.perf_counter()
        result = self.env.step(action)
        self.step_seconds += time.perf_counter() - tic
        self.step_calls += 1
        return result


class StepClock(gym.Wrapper):
    """Stamps each ``step``'s start and end (``time.monotonic()``, comparable across
    processes) into its info as ``step_start`` / ``step_end``."""

    def step(self, action):
        start = time.monotonic()
        observation, reward, terminated, truncated, info = self.env.step(action)
        return observation, reward, terminated, truncated, {**info, "step_start": start, "step_end": time.monotonic()}


def _lockstep_timeline(make: Any, steps: int, seed: int = 0) -> np.ndarray:
    """Per step of ``AsyncVectorEnv`` x2 over ``StepClock(make())``, in seconds: (sending the
    actions, from the send to the later worker's step start, the slower worker's step,
    from the later step end to the main having both results, the whole vector step)."""
    vec = gym.vector.AsyncVectorEnv([lambda: StepClock(make())] * 2)
    vec.reset(seed=seed)
    space = vec.single_action_space
    rng = np.random.default_rng(seed)
    rows = []
    for _ in range(steps):
        actions = rng.uniform(space.low, space.high, size=(2, space.shape[0])).astype(np.float32)
        sent = time.monotonic()
        vec.step_async(actions)
        queued = time.monotonic()
        info = vec.step_wait()[4]
        done = time.monotonic()
        if "step_start" in info and info["_step_start"].all():  # (not the step that resets a finished sub-env)
            start, end = info["step_start"], info["step_end"]
            rows.append((queued - sent, start.max() - sent, (end - start).max(), done - end.max(), done - sent))
    vec.close()
    return np.array(rows)


def _mean_step_seconds(timers: Any) -> float:
    """Mean seconds per ``step`` over one ``StepTimer`` or all of a vector env's workers."""
    if isinstance(timers, StepTimer):
        return timers.step_seconds / timers.step_calls
    return sum(timers.call("step_seconds")) / sum(timers.call("step_calls"))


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
    return lambda: StepTimer(gym.wrappers.TimeLimit(StandInEnv(physics_steps, num_actions, payload), 100))


def _steps_per_s(env: Any, batch: int, steps: int, seed: int = 0, step_times: list[float] | None = None,
                 window: list[float] | None = None) -> float:
    """Env steps per second (summed over a vector env's sub-envs) under uniform random
    targets; ``step_times`` collects the seconds of each call, ``window`` the
    ``time.monotonic()`` start and end of the timed loop (comparable across processes)."""
    rng = np.random.default_rng(seed)
    space = env.single_action_space if batch > 1 else env.action_space
    env.reset(seed=seed)
    actions = rng.uniform(space.low, space.high, size=(steps, batch, space.shape[0])).astype(np.float32)
    if window is not None:
        window.append(time.monotonic())
    start = time.perf_counter()
    for k in range(steps):
        tic = time.perf_counter()
        env.step(actions[k] if batch > 1 else actions[k, 0])  # vector envs reset finished sub-envs themselves
        if step_times is not None:
            step_times.append(time.perf_counter() - tic)
    elapsed = time.perf_counter() - start
    if window is not None:
        window.append(time.monotonic())
    return batch * steps / elapsed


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
print("ready", flush=True)
sys.stdin.readline()  # the parent starts every process at once
window = []
_steps_per_s(env, 1, int(sys.argv[2]), window=window)
print(*window)
"""


def _independent_processes(env_id: str, steps: int, count: int = 2) -> float:
    """Steps per second of ``count`` processes stepping one env each, released together
    once all have built their env: all steps over the time from the first process's start
    to the last one's end."""
    procs = [subprocess.Popen([sys.executable, "-c", _SOLO, env_id, str(steps)], stdin=subprocess.PIPE,
                              stdout=subprocess.PIPE, text=True) for _ in range(count)]
    for p in procs:
        if p.stdout.readline().strip() != "ready":
            raise RuntimeError(f"independent-process reference failed to start (exit code {p.wait()})")
    for p in procs:
        p.stdin.write("go\n")
        p.stdin.flush()
    windows = [[float(x) for x in p.communicate(timeout=600)[0].split()[-2:]] for p in procs]
    return count * steps / (max(end for _, end in windows) - min(start for start, _ in windows))


def _make_kite(env_id: str) -> Any:
    return lambda: StepTimer(gym.make(env_id, max_contacts=32))  # fixed-size info: vector envs stack it


def _lockstep(make: Any, steps: int, step_times: list[float] | None = None) -> tuple[float, float, float]:
    """(steps/s of one env, steps/s of ``AsyncVectorEnv`` x2, the workers' mean ``step``
    time over the lone env's) for a ``StepTimer``-wrapped env factory."""
    lone = make()
    single = _steps_per_s(lone, 1, steps, step_times=step_times)
    alone = _mean_step_seconds(lone)
    lone.close()
    vec = gym.vector.AsyncVectorEnv([make] * 2)
    both = _steps_per_s(vec, 2, steps)
    slowdown = _mean_step_seconds(vec) / alone
    vec.close()
    return single, both, slowdown


def run(quick: bool = False, env_id: str = ENV_ID, rounds: int | None = None) -> dict[str, Any]:
    """Interleaved rounds; speed-ups are medians of the per-round ratios, so the machine's
    drift between rounds cancels (it drifts by 30 % or more)."""
    rounds = rounds or (3 if quick else 9)
    steps = 100 if quick else 300
    figures: dict[str, list[float]] = {}

    def record(key: str, values: tuple[float, ...]) -> None:
        for name, value in zip(("single", "async", "worker_slowdown"), values):
            figures.setdefault(f"{key}_{name}", []).append(value)

    make = _make_kite(env_id)
    probe = gym.make(env_id)
    num_actions = probe.action_space.shape[0]
    probe.close()
    step_times: list[float] = []
    timelines: list[np.ndarray] = []
    payload = _payload_of(env_id)
    for _ in range(rounds):
        record("kite", _lockstep(make, steps, step_times))
        figures.setdefault("independent", []).append(_independent_processes(env_id, steps))
        record("physics", _lockstep(_make_physics_only(env_id), steps))
        timelines.append(_lockstep_timeline(_make_physics_only(env_id), steps))
        physics_steps = _stand_in_steps_for(1.0 / figures["kite_single"][-1], num_actions)
        record("stand_in", _lockstep(_make_stand_in(physics_steps, num_actions), steps))
        record("payload", _lockstep(_make_stand_in(physics_steps, num_actions, payload), steps))
    med = {k: float(np.median(v)) for k, v in figures.items()}

    def speedup(num: str, den: str) -> float:
        return float(np.median(np.divide(figures[num], figures[den])))

    return {"env_id": env_id, "single_env_steps_per_s": med["kite_single"],
            "async_2_workers_steps_per_s": med["kite_async"], "speedup": speedup("kite_async", "kite_single"),
            "two_independent_processes_steps_per_s": med["independent"],
            "machine_ceiling_speedup": speedup("independent", "kite_single"),
            "physics_only_single_steps_per_s": med["physics_single"],
            "physics_only_lockstep_speedup": speedup("physics_async", "physics_single"),
            "stand_in_single_steps_per_s": med["stand_in_single"],
            "stand_in_async_2_workers_steps_per_s": med["stand_in_async"],
            "stand_in_lockstep_speedup": speedup("stand_in_async", "stand_in_single"),
            "lockstep_with_our_payload_speedup": speedup("payload_async", "payload_single"),
            "straggler_factor": _straggler_factor(step_times),
            "worker_step_slowdown": med["kite_worker_slowdown"],
            "physics_only_worker_step_slowdown": med["physics_worker_slowdown"],
            "stand_in_worker_step_slowdown": med["stand_in_worker_slowdown"],
            # where a lock-step step of the bare physics goes (medians over all rounds' steps, ms)
            "physics_only_lockstep_timeline_ms": dict(zip(
                ("send", "to_later_worker_start", "slower_worker_step", "later_end_to_results", "vector_step"),
                (1e3 * np.median(np.concatenate(timelines), axis=0)).tolist())),
            "steps_per_worker": steps, "rounds": rounds, "all_rounds": figures}


def format_table(result: dict[str, Any]) -> str:
    return "\n".join([
        f"{result['env_id']}: 1 env {result['single_env_steps_per_s']:.0f} steps/s; AsyncVectorEnv x2 "
        f"{result['async_2_workers_steps_per_s']:.0f} steps/s -> {result['speedup']:.2f}x",
        f"references: two independent processes {result['machine_ceiling_speedup']:.2f}x (machine ceiling); "
        f"AsyncVectorEnv x2 of our scene's bare physics "
        f"({result['physics_only_single_steps_per_s']:.0f} steps/s alone: "
        f"mj_step x {SUBSTEPS}, no sensor, no Python) {result['physics_only_lockstep_speedup']:.2f}x; "
        f"of a same-cost stand-in env (a falling box) ({result['stand_in_single_steps_per_s']:.0f} steps/s alone) "
        f"{result['stand_in_lockstep_speedup']:.2f}x (lock-step, small working set); the same stand-in returning our "
        f"observation and info {result['lockstep_with_our_payload_speedup']:.2f}x",
        f"our step times vary (contacts, resets): the slower of two random steps is {result['straggler_factor']:.2f}x "
        f"the mean step, which a lock-step vector env waits for every step",
        f"inside the workers, env.step itself (MuJoCo's C included) takes {result['worker_step_slowdown']:.2f}x "
        f"its time in a lone env; bare physics {result['physics_only_worker_step_slowdown']:.2f}x; the falling box "
        f"{result['stand_in_worker_step_slowdown']:.2f}x",
        "a lock-step step of the bare physics, medians in ms: the main sends the actions in {send:.2f}; the later "
        "worker starts {to_later_worker_start:.2f} after the send began; the slower worker steps "
        "{slower_worker_step:.2f}; the main holds both results {later_end_to_results:.2f} after the later worker "
        "ends; the whole vector step takes {vector_step:.2f}".format(**result["physics_only_lockstep_timeline_ms"]),
        f"(random targets, {result['steps_per_worker']} steps per worker; medians of {result['rounds']} "
        f"interleaved rounds' ratios)",
    ])

