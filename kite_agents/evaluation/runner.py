"""Episodes, and the backends that run them: inline, a local process pool, Ray.

The unit of work is one whole episode of one agent in one cell with one seed. Its
outcome depends only on (agent, options, cell, env kwargs, seed): the env is reset with
``env.reset(seed=seed)`` and the agent with ``agent.reset(seed)``, so results are equal
episode by episode whatever the backend, the number of workers and the order in which
episodes ran.

Backends:

- ``inline`` (``--workers 0``): in this process; a crash ends the run (the journal keeps
  what finished).
- ``local`` (``--workers N``): N worker processes (``spawn``), each keeping the envs and
  agents it built (a few cells at a time) and running whole episodes; not a lock-step
  vector env. A worker that dies (SIGKILL, segfault, out of memory) costs only its
  episode in flight: it is replaced and the episode retried once, then recorded with an
  ``error``.
- ``ray``: the same episodes on Ray actors (one CPU each), on a local Ray instance or on
  the cluster at ``address``; dead actors are replaced and their episode retried the same way.

Scheduling keeps a worker on one (agent, cell) while it has episodes left and spreads
workers over different cells first, so per-process setup (the expert's grasp search:
seconds per robot and process) is paid as few times as possible.
"""

from __future__ import annotations

import collections
import json
import os
import signal
import time
import traceback
from dataclasses import dataclass, field
from multiprocessing import connection, get_context
from typing import Any, Callable, Iterator

import numpy as np

DEATH_RETRIES = 1  # a worker dying during an episode gets it retried this many times
_CACHE_SIZE = 3  # (agent, cell) envs+agents a worker keeps


@dataclass(frozen=True)
class Job:
    """Everything a worker needs to run episodes of one agent in one cell (picklable)."""

    agent: str
    options: str  # JSON object, keys sorted (hashable, and exactly what results files record)
    task: str
    source: str | None
    target: str
    robot_file: str | None
    env_kwargs: str  # JSON object, keys sorted
    robot_options: str = "{}"  # JSON object, keys sorted: the robot file's import options

    @property
    def env_id(self) -> str:
        return f"KITE/{self.task}-{self.target}-v0"

    @property
    def group(self) -> tuple:
        return (self.agent, self.task, self.source, self.target)


@dataclass(frozen=True)
class Episode:
    """One episode to run; ``video`` is an mp4 path to record it to, or None."""

    job: Job
    seed: int
    video: str | None = None


# ----------------------------------------------------------------------------- one episode
_WORKER_CACHE: "collections.OrderedDict[tuple, tuple[Any, Any]]" = collections.OrderedDict()


def _build(job: Job, render: bool) -> tuple[Any, Any]:
    import gymnasium as gym

    from kite_agents.evaluation.cells import Cell
    from kite_agents.interface import make_agent

    Cell(job.task, job.source, job.target, job.robot_file, job.robot_options).register()  # an imported target
    kwargs = json.loads(job.env_kwargs)
    if render:
        kwargs["render_mode"] = "rgb_array"
    env = gym.make(job.env_id, **kwargs)
    agent = make_agent(job.agent, env, source=job.source, **json.loads(job.options))
    return env, agent


def _env_and_agent(job: Job, render: bool) -> tuple[Any, Any]:
    key = (job, render)
    if key in _WORKER_CACHE:
        _WORKER_CACHE.move_to_end(key)
        return _WORKER_CACHE[key]
    built = _build(job, render)
    _WORKER_CACHE[key] = built
    while len(_WORKER_CACHE) > _CACHE_SIZE:
        _, (env, _agent) = _WORKER_CACHE.popitem(last=False)
        env.close()
    return built


def _error_record(seed: int, message: str) -> dict[str, Any]:
    return {"seed": seed, "success": False, "return": 0.0, "length": 0, "failure": None,
            "agent_ms_per_step": None, "error": message}


def run_episode(episode: Episode) -> dict[str, Any]:
    """Run one whole episode and return its record (the schema's episode fields).

    An exception from the env or the agent does not propagate: the record carries it
    in ``error`` (the episode counts as a failure), since rerunning the same seed would
    raise it again.
    """
    seed = episode.seed
    try:
        env, agent = _env_and_agent(episode.job, render=episode.video is not None)
        frames: list[np.ndarray] = []
        obs, info = env.reset(seed=seed)
        agent.reset(seed)
        if episode.video:
            frames.append(env.render())
        total, length, act_s = 0.0, 0, 0.0
        terminated = truncated = False
        while not (terminated or truncated):
            tic = time.perf_counter()
            action = agent.act(obs)
            act_s += time.perf_counter() - tic
            obs, reward, terminated, truncated, info = env.step(action)
            total += float(reward)
            length += 1
            if episode.video:
                frames.append(env.render())
        success = bool(info.get("is_success", False))
        failure = None
        if not success:
            failure = info.get("failure") or info.get("unstable") or ("time limit" if truncated else "ended")
        if episode.video:
            _write_video(episode.video, frames, env.metadata.get("render_fps", 20))
        return {"seed": seed, "success": success, "return": total, "length": length, "failure": failure,
                "agent_ms_per_step": round(1e3 * act_s / max(length, 1), 4), "error": None}
    except Exception as err:  # noqa: BLE001 - recorded, not swallowed: see the docstring
        last = traceback.extract_tb(err.__traceback__)[-1]
        return _error_record(seed, f"{type(err).__name__}: {err} (at {os.path.basename(last.filename)}:{last.lineno})")


def timed_episode(episode: Episode) -> tuple[dict[str, Any], float, bool]:
    """(record, wall seconds, whether this process ran this job for the first time):
    what a worker sends back, so the scheduler can tell set-up cost from episode cost."""
    first = not any(key[0] == episode.job for key in _WORKER_CACHE)
    tic = time.perf_counter()
    record = run_episode(episode)
    return record, time.perf_counter() - tic, first


def _write_video(path: str, frames: list[np.ndarray], fps: int) -> None:
    import imageio.v2 as imageio

    os.makedirs(os.path.dirname(path) or ".", exist_ok=True)
    with imageio.get_writer(path, fps=fps, codec="libx264", macro_block_size=8) as writer:
        for frame in frames:
            writer.append_data(frame)


# ----------------------------------------------------------------------------- scheduling
@dataclass
class Scheduler:
    """Hands out episodes. A worker stays on its (agent, cell) while it has episodes
    left, then takes a cell nobody is on. When every cell with episodes left is taken, it
    helps the one with most left only if that ends it sooner despite the set-up a new
    process pays there (measured: a process's first episode of the cell minus the typical
    one), else it waits; so a slow per-process search (the expert's plan search) is not
    paid again for a few episodes. Outcomes never depend on this."""

    queues: "collections.OrderedDict[tuple, collections.deque[Episode]]" = field(
        default_factory=collections.OrderedDict)
    attempts: dict[Episode, int] = field(default_factory=dict)
    _last: dict[int, tuple] = field(default_factory=dict)
    _busy: collections.Counter = field(default_factory=collections.Counter)
    _owner: dict[tuple, int] = field(default_factory=dict)  # the worker that opened a cell and is still on it
    _first_s: dict[tuple, list[float]] = field(default_factory=dict)
    _later_s: dict[tuple, list[float]] = field(default_factory=dict)

    @classmethod
    def of(cls, episodes: list[Episode]) -> "Scheduler":
        s = cls()
        for e in episodes:
            s.queues.setdefault(e.job.group, collections.deque()).append(e)
        return s

    def __len__(self) -> int:
        return sum(len(q) for q in self.queues.values())

    def _worth_helping(self, group: tuple) -> bool:
        firsts, laters = self._first_s.get(group), self._later_s.get(group)
        if not firsts or not laters:
            return False  # its set-up cost is not known yet
        typical = float(np.median(laters))
        setup = max(0.0, max(firsts) - typical)
        # b workers finish work W alone at W / b; with a helper that first spends S on set-up,
        # at (W + S) / (b + 1): sooner exactly when S < W / b
        return setup < len(self.queues[group]) * typical / max(self._busy[group], 1)

    def take(self, worker: int) -> Episode | None:
        """The next episode for ``worker``, or None (nothing left, or better to wait)."""
        group = self._last.get(worker)
        if group is None or not self.queues.get(group):
            open_groups = [g for g, q in self.queues.items() if q]
            # a cell between two episodes of its owner is not free for others
            idle = [g for g in open_groups if self._busy[g] == 0 and self._owner.get(g, worker) == worker]
            helpable = sorted((g for g in open_groups if self._worth_helping(g)), key=lambda g: -len(self.queues[g]))
            if idle:
                group = idle[0]
            elif helpable:
                group = helpable[0]
            else:
                return None
        previous = self._last.get(worker)
        if previous != group and self._owner.get(previous) == worker:
            del self._owner[previous]  # its owner moved on
        self._owner.setdefault(group, worker)
        self._last[worker] = group
        self._busy[group] += 1
        return self.queues[group].popleft()

    def done(self, episode: Episode, seconds: float | None = None, first: bool = False) -> None:
        """``episode`` finished (in ``seconds``, the process's ``first`` of its job)."""
        group = episode.job.group
        self._busy[group] -= 1
        if seconds is not None:
            (self._first_s if first else self._later_s).setdefault(group, []).append(seconds)

    def died(self, episode: Episode) -> bool:
        """The worker running ``episode`` died; True if it goes back in the queue (retry)."""
        self._busy[episode.job.group] -= 1
        self.attempts[episode] = self.attempts.get(episode, 0) + 1
        if self.attempts[episode] <= DEATH_RETRIES:
            self.queues[episode.job.group].appendleft(episode)
            return True
        return False


def _death_record(episode: Episode, how: str) -> dict[str, Any]:
    return _error_record(episode.seed, f"the worker process died during this episode {1 + DEATH_RETRIES} times "
                                       f"(last: {how}); not retried again")


Results = Iterator[tuple[Episode, dict[str, Any]]]


def run_inline(episodes: list[Episode]) -> Results:
    """Run the episodes in this process, in order."""
    for episode in episodes:
        yield episode, run_episode(episode)


# ----------------------------------------------------------------------------- local pool
_READY = "ready"  # a worker's first message: it started and can take episodes


class WorkerStartError(RuntimeError):
    """A worker process died before it could take an episode (not an episode's fault)."""


def _worker_main(conn: connection.Connection) -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the parent's to handle
    if os.name == "posix":
        os.environ.setdefault("MUJOCO_GL", "egl")  # headless frames for videos (if MuJoCo is not loaded yet)
    conn.send(_READY)
    while True:
        try:
            episode = conn.recv()
        except EOFError:
            return
        if episode is None:
            return
        conn.send(timed_episode(episode))


#: One BLAS/OpenMP thread per worker process (as Ray does for its workers): N workers
#: with a thread per core each would oversubscribe the cores. A value the user set wins.
WORKER_THREADS_ENV = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}


class _Worker:
    def __init__(self, ctx: Any) -> None:
        self.conn, child = ctx.Pipe()
        self.process = ctx.Process(target=_worker_main, args=(child,), daemon=True)
        added = {k: v for k, v in WORKER_THREADS_ENV.items() if k not in os.environ}
        os.environ.update(added)  # a spawned child copies the environment at start()
        try:
            self.process.start()
        finally:
            for key in added:
                os.environ.pop(key, None)
        child.close()
        self.episode: Episode | None = None
        self.ready = False

    def stop(self, kill: bool = False) -> None:
        if kill:
            self.process.kill()
        else:
            try:
                self.conn.send(None)
            except (BrokenPipeError, OSError):
                pass
        self.process.join(timeout=5)
        if self.process.is_alive():
            self.process.kill()
            self.process.join()
        self.conn.close()


def _how_it_died(process: Any) -> str:
    code = process.exitcode
    if code is not None and code < 0:
        try:
            return f"killed by {signal.Signals(-code).name}"
        except ValueError:
            return f"killed by signal {-code}"
    return f"exit code {code}"


def run_local(episodes: list[Episode], workers: int, on_death: Callable[[Episode, str], None] | None = None) -> Results:
    """Run the episodes on ``workers`` spawned processes; yields (episode, record) as they finish."""
    ctx = get_context("spawn")
    scheduler = Scheduler.of(episodes)
    pool = [_Worker(ctx) for _ in range(max(1, min(workers, len(episodes))))]
    try:
        while True:
            for i, w in enumerate(pool):
                if w.episode is None:
                    w.episode = scheduler.take(i)
                    if w.episode is not None:
                        try:
                            w.conn.send(w.episode)
                        except (BrokenPipeError, OSError):
                            pass  # it died while idle: its sentinel is ready, handled below as a death
            busy = [w for w in pool if w.episode is not None]
            if not busy:
                return
            ready = connection.wait([w.conn for w in busy] + [w.process.sentinel for w in busy])
            for i, w in enumerate(pool):
                if w.episode is None or (w.conn not in ready and w.process.sentinel not in ready):
                    continue
                episode, reply, dead = w.episode, None, False
                try:
                    if w.conn.poll():
                        reply = w.conn.recv()
                except (EOFError, OSError):
                    dead = True  # its end of the pipe closed: it is gone or going
                    w.process.join(timeout=5)
                if reply == _READY:
                    w.ready = True
                    continue
                if reply is not None:
                    w.episode = None
                    record, seconds, first = reply
                    scheduler.done(episode, seconds, first)
                    yield episode, record
                    continue
                if not dead and w.process.is_alive():
                    continue  # woke before the whole message arrived; wait for the rest
                how = _how_it_died(w.process)
                if not w.ready:
                    raise WorkerStartError(
                        f"a worker process died before it could start ({how}; its traceback is above). A script "
                        "that runs evaluations with worker processes needs the `if __name__ == \"__main__\":` "
                        "guard (they are spawned and import the script); or run with workers=0")
                w.stop(kill=True)
                pool[i] = _Worker(ctx)
                if on_death:
                    on_death(episode, how)
                if not scheduler.died(episode):
                    yield episode, _death_record(episode, how)
    finally:
        for w in pool:
            w.stop(kill=w.episode is not None)


# ----------------------------------------------------------------------------- ray
class EpisodeActor:
    """A Ray actor running whole episodes (the same code as a local worker)."""

    def pid(self) -> int:
        return os.getpid()

    def run(self, episode: Episode) -> tuple[dict[str, Any], float, bool]:
        return timed_episode(episode)


def _import_ray() -> Any:
    try:
        import ray
    except ImportError:
        raise RuntimeError("--backend ray needs the ray package: pip install 'kite-suite[ray]'") from None
    return ray


def ray_init(address: str | None = None, num_cpus: int | None = None) -> bool:
    """Connect to Ray: the cluster at ``address``, else a new local instance with
    ``num_cpus`` CPUs (default: all of this machine's). Returns True if this call
    started or joined it (so the caller should shut it down), False if Ray was already up."""
    ray = _import_ray()
    if ray.is_initialized():
        return False
    if address:
        ray.init(address=address, log_to_driver=False)
    else:
        ray.init(num_cpus=num_cpus, include_dashboard=False, log_to_driver=False)
    return True


def run_ray(episodes: list[Episode], workers: int | None = None, address: str | None = None,
            on_death: Callable[[Episode, str], None] | None = None) -> Results:
    """Run the episodes on Ray actors (one CPU each; ``workers`` of them, default: the
    cluster's CPUs); yields (episode, record) as they finish."""
    ray = _import_ray()
    started = ray_init(address, num_cpus=workers)
    try:
        remote = ray.remote(num_cpus=1, max_restarts=0)(EpisodeActor)
        count = workers or int(ray.cluster_resources().get("CPU", 1))
        actors = [remote.remote() for _ in range(max(1, min(count, len(episodes))))]
        scheduler = Scheduler.of(episodes)
        flying: dict[Any, tuple[int, Episode]] = {}
        try:
            while True:
                busy = {i for i, _ in flying.values()}
                for i in range(len(actors)):
                    if i not in busy:
                        episode = scheduler.take(i)
                        if episode is not None:
                            flying[actors[i].run.remote(episode)] = (i, episode)
                if not flying:
                    return
                ready, _ = ray.wait(list(flying), num_returns=1)
                for ref in ready:
                    i, episode = flying.pop(ref)
                    try:
                        record, seconds, first = ray.get(ref)
                    except (ray.exceptions.RayActorError, ray.exceptions.WorkerCrashedError) as err:
                        how = f"Ray actor died ({type(err).__name__})"
                        ray.kill(actors[i], no_restart=True)
                        actors[i] = remote.remote()
                        if on_death:
                            on_death(episode, how)
                        if not scheduler.died(episode):
                            yield episode, _death_record(episode, how)
                        continue
                    scheduler.done(episode, seconds, first)
                    yield episode, record
        finally:
            for actor in actors:
                ray.kill(actor, no_restart=True)
    finally:
        if started:
            ray.shutdown()
