"""One evaluation run: agents x cells x seeds -> a journal, then a checked results file.

:func:`evaluate` is what ``kite-eval`` calls; scripts can call it directly::

    from kite_agents.evaluation import Evaluation, evaluate, custom_cells
    spec = Evaluation(agents=[("expert", {})],
                      cells=custom_cells(["KeyboardPress"], "WujiHand", ["AllegroHand"]), episodes=10)
    doc = evaluate(spec, "results.json", workers=2)
"""

from __future__ import annotations

import datetime as _dt
import json
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import gymnasium as gym

import kite_envs
from kite_agents.evaluation import results as R
from kite_agents.evaluation import runner
from kite_agents.evaluation.cells import Cell
from kite_agents.interface import agent_factory, make_agent
from kite_envs import seeds as S


@dataclass
class Evaluation:
    """What to evaluate (everything that decides the outcomes).

    Attributes:
        agents: (name, options) per agent; names as :func:`kite_agents.make_agent` takes them.
        cells: the (task, source, target) settings.
        protocol: ``"grid"``, ``"matrix"`` or ``"custom"`` (recorded in the results).
        episodes: episodes per cell, seeds ``first_seed .. first_seed + episodes - 1``.
        first_seed: default the canonical evaluation seeds (``kite_envs.seeds``).
        allow_train_seeds: permit seeds in the training/demonstration range ``[0, TRAIN_SEED_END)``.
        env_kwargs: extra ``gym.make`` keyword arguments ({} = the benchmark's defaults).
    """

    agents: list[tuple[str, dict[str, Any]]]
    cells: list[Cell]
    protocol: str = "custom"
    episodes: int = S.EVAL_EPISODES
    first_seed: int = S.EVAL_SEED_START
    allow_train_seeds: bool = False
    env_kwargs: dict[str, Any] = field(default_factory=dict)

    @property
    def seeds(self) -> range:
        return range(self.first_seed, self.first_seed + self.episodes)

    def check(self) -> None:
        """Raise ``ValueError`` for an empty or inconsistent request or training seeds."""
        if not self.agents:
            raise ValueError("no agent to evaluate")
        if not self.cells:
            raise ValueError("no cell to evaluate")
        names = [n for n, _ in self.agents]
        if len(set(n.lower() for n in names)) != len(names):
            raise ValueError(f"an agent is named twice: {', '.join(names)}")
        if self.episodes < 1:
            raise ValueError(f"episodes must be >= 1, got {self.episodes}")
        if self.first_seed < 0:
            raise ValueError(f"seeds must be >= 0, got {self.first_seed}")
        if self.first_seed < S.TRAIN_SEED_END and not self.allow_train_seeds:
            last = self.first_seed + self.episodes - 1
            raise ValueError(f"seeds {self.first_seed}..{last} overlap the training/demonstration seeds "
                             f"[0, {S.TRAIN_SEED_END}); evaluate on seeds >= {S.TRAIN_SEED_END} (default "
                             f"{S.EVAL_SEED_START}) or pass --allow-train-seeds")
        for key, value in [*self.env_kwargs.items(), *(kv for _, o in self.agents for kv in o.items())]:
            try:
                json.dumps(value)
            except TypeError:
                raise ValueError(f"option {key}={value!r} is not JSON (results files record every option)") from None


def _json(obj: dict[str, Any]) -> str:
    return json.dumps(obj, sort_keys=True)


def _agent_name(name: str) -> str:
    return name if ":" in name else name.lower()


def preflight(spec: Evaluation) -> tuple[list[dict[str, Any]], dict[tuple[str, tuple], str | None]]:
    """Build every env once and every agent for it, before any episode runs, so a bad
    option, a missing checkpoint or an env that cannot be made fails the run at once.

    Returns the results file's ``agents`` entries and the checkpoint hash per
    (agent, cell key).
    """
    for name, _ in spec.agents:
        agent_factory(name)  # unknown names fail here, listing the valid ones
    meta: dict[str, dict[str, Any]] = {}
    checkpoints: dict[tuple[str, tuple], str | None] = {}
    for cell in spec.cells:
        cell.register()
        env = gym.make(cell.env_id, **spec.env_kwargs)
        try:
            for name, options in spec.agents:
                agent = make_agent(name, env, source=cell.source, **options)
                key = _agent_name(name)
                entry = {"name": key, "version": str(agent.version), "privileged": bool(agent.privileged),
                         "options": dict(options)}
                if key in meta and (meta[key]["version"], meta[key]["privileged"]) != (entry["version"],
                                                                                      entry["privileged"]):
                    raise ValueError(f"agent {key!r} reports different versions or privileged flags per cell")
                meta.setdefault(key, entry)
                checkpoints[(key, cell.key)] = agent.checkpoint
        finally:
            env.close()
    agents = []
    for name, _ in spec.agents:
        entry = dict(meta[_agent_name(name)])
        hashes = {h for (a, _), h in checkpoints.items() if a == entry["name"]}
        entry["checkpoint"] = hashes.pop() if len(hashes) == 1 else None
        agents.append(entry)
    return agents, checkpoints


def _video_path(video_dir: Path, agent: str, cell: Cell, seed: int) -> str:
    safe_agent = agent.replace(":", "_").replace("/", "_")
    return str(video_dir / safe_agent / f"{cell.task}-{cell.source}-to-{cell.target}-seed{seed}.mp4")


def evaluate(spec: Evaluation, out: str | Path, *, backend: str = "local", workers: int | None = None,
             address: str | None = None, resume: bool = False, overwrite: bool = False,
             video_dir: str | Path | None = None, video_episodes: int = 1, progress: bool = True,
             command: str = "") -> dict[str, Any]:
    """Run ``spec``, journal each episode beside ``out``, then write and return the results.

    Args:
        out: the results file; the journal is :func:`results.journal_path` of it.
        backend: ``"local"`` (``workers`` processes; 0 = in this process) or ``"ray"``.
        workers: processes or Ray actors (default: this machine's cores / the cluster's CPUs).
        address: Ray cluster address (default: start a local Ray instance).
        resume: continue the journal of an interrupted run of the same evaluation.
        overwrite: replace an existing results file or journal instead of refusing.
        video_dir: record the first ``video_episodes`` episodes of each cell as mp4 there.
        progress: show a progress bar (stderr).
        command: the command line to record.

    Raises:
        ValueError / LookupError: a bad request (see :meth:`Evaluation.check`, :func:`preflight`).
        FileExistsError: ``out`` or its journal exists and neither ``resume`` nor ``overwrite``.
        results.ResultsError: the journal to resume is from another evaluation or malformed.
        KeyboardInterrupt: after stopping the workers; the journal holds every finished episode.
    """
    from tqdm import tqdm

    spec.check()
    if backend not in ("local", "ray"):
        raise ValueError(f"unknown backend {backend!r}; valid backends: local, ray")
    out = Path(out)
    journal_file = R.journal_path(out)
    if not resume and not overwrite:
        for path in (out, journal_file):
            if path.exists():
                raise FileExistsError(f"{path} exists; pass --resume to continue that run, --overwrite to replace "
                                      f"it, or choose another --out")
    agents, checkpoints = preflight(spec)
    if overwrite and not resume:
        out.unlink(missing_ok=True)  # no stale results beside the new run's journal
    config = {
        "protocol": {"kind": spec.protocol, "episodes_per_cell": spec.episodes, "first_seed": spec.first_seed,
                     "last_seed": spec.first_seed + spec.episodes - 1,
                     "train_seeds_allowed": spec.first_seed < S.TRAIN_SEED_END},
        "env_kwargs": dict(spec.env_kwargs),
        "agents": agents,
        "cells": [cell.describe() for cell in spec.cells],
        "suite_version": kite_envs.__version__,
    }
    config = json.loads(_json(config))  # exactly what the journal header holds
    journal = R.Journal.resume(journal_file, config) if resume else R.Journal.create(journal_file, config)
    resumed = len(journal.done)

    todo = []
    for agent in agents:
        name = agent["name"]
        for cell in spec.cells:
            job = runner.Job(name, _json(agent["options"]), cell.task, cell.source, cell.target, cell.robot_file,
                             _json(spec.env_kwargs), cell.robot_options)
            for index, seed in enumerate(spec.seeds):
                if (name, *cell.key, seed) in journal.done:
                    continue
                video = (_video_path(Path(video_dir), name, cell, seed)
                         if video_dir is not None and index < video_episodes else None)
                todo.append(runner.Episode(job, seed, video))
    total = len(agents) * len(spec.cells) * spec.episodes
    if workers is None and backend == "local":
        import os

        workers = os.cpu_count() or 1
    started = time.perf_counter()
    bar = tqdm(total=total, initial=resumed, unit="ep", desc="kite-eval", disable=not progress, dynamic_ncols=True,
               file=sys.stderr)

    def on_death(episode: runner.Episode, how: str) -> None:
        bar.write(f"kite-eval: a worker died ({how}) during {episode.job.agent} {episode.job.env_id} "
                  f"seed {episode.seed}; replaced it")

    stream: runner.Results | None = None
    try:
        if not todo:
            stream = iter(())
        elif backend == "ray":
            stream = runner.run_ray(todo, workers, address, on_death)
        elif workers == 0:
            stream = runner.run_inline(todo)
        else:
            stream = runner.run_local(todo, workers, on_death)
        for episode, record in stream:
            job = episode.job
            journal.append({"agent": job.agent, "task": job.task, "source": job.source, "target": job.target,
                            **record})
            bar.set_postfix_str(f"{job.agent} {job.task} {job.target}", refresh=False)
            bar.update(1)
    finally:
        if stream is not None and hasattr(stream, "close"):
            stream.close()  # stops the workers now, also when the loop body raised (Ctrl-C)
        bar.close()
        journal.close()

    lines = list(journal.done.values())
    cells = []
    for agent in agents:
        for cell in spec.cells:
            episodes = R.iter_cell_lines(lines, agent["name"], cell.key)
            cells.append({"agent": agent["name"], **cell.describe(),
                          "checkpoint": checkpoints[(agent["name"], cell.key)],
                          "summary": R.summarize(episodes), "episodes": episodes})
    doc = {
        "schema_version": R.SCHEMA_VERSION,
        "suite_version": config["suite_version"],
        "command": command,
        "created": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
        "protocol": config["protocol"],
        "env_kwargs": config["env_kwargs"],
        "run": {"backend": "inline" if backend == "local" and workers == 0 else backend,
                "workers": int(workers or 0), "wall_s": round(time.perf_counter() - started, 3),
                "resumed_episodes": resumed},
        "agents": agents,
        "cells": cells,
    }
    R.write_results(doc, out)
    return doc
