"""``kite-bench synthetic``: decoder training triples per minute, beside batched FK alone.

For every built-in, :class:`kite_agents.synthetic.SyntheticIntents` draws batches of
4096 triples (sampling, FK, patches, masks, targets) on one core, and the same run times
the embodiment's batched FK of those configurations alone: the ratio is what the
sampling, masking and patch building around FK cost. Then two processes draw batches at
once, one per core (each its own sampler and seed, timed after a warm-up batch): their
triples together over the slower one's time. Target (the KITE-agent issue): >= 5 M
triples per minute on 2 cores.
"""

from __future__ import annotations

import functools
import multiprocessing
import time
from concurrent.futures import ProcessPoolExecutor
from typing import Any

import numpy as np

import kite_envs
from kite_agents.synthetic import SyntheticIntents

BATCH = 4096
CORES = 2


@functools.lru_cache(maxsize=None)
def _sampler(name: str, seed: int) -> SyntheticIntents:
    return SyntheticIntents(kite_envs.embodiments.load(name), seed=seed)


def _timed_batches(name: str, seed: int, repeats: int) -> float:
    """Seconds for ``repeats`` batches of ``name``'s triples in this process, after one untimed batch."""
    sampler = _sampler(name, seed)
    sampler.sample(BATCH)
    tic = time.perf_counter()
    for _ in range(repeats):
        sampler.sample(BATCH)
    return time.perf_counter() - tic


def _ready() -> None:
    """A no-op task: makes a pool worker import NumPy and the suite before any timing."""


def run(quick: bool = False) -> dict[str, Any]:
    repeats = 2 if quick else 8
    rows = []
    names = kite_envs.embodiments.names()
    for name in names:
        embodiment = kite_envs.embodiments.load(name)
        sampler = SyntheticIntents(embodiment, seed=0)
        batch = sampler.sample(BATCH)  # warm-up
        tic = time.perf_counter()
        for _ in range(repeats):
            batch = sampler.sample(BATCH)
        sample_s = (time.perf_counter() - tic) / repeats
        q = batch.q_c.astype(np.float64)
        tic = time.perf_counter()
        for _ in range(repeats):
            embodiment.fk(q)
        fk_s = (time.perf_counter() - tic) / repeats
        rows.append({"embodiment": name, "triples_per_min": BATCH / sample_s * 60, "fk_per_min": BATCH / fk_s * 60,
                     "cost_vs_fk": sample_s / fk_s})
    with ProcessPoolExecutor(CORES, mp_context=multiprocessing.get_context("spawn")) as pool:
        for future in [pool.submit(_ready) for _ in range(CORES)]:
            future.result()
        for row in rows:
            seconds = list(pool.map(_timed_batches, [row["embodiment"]] * CORES, range(1, CORES + 1),
                                    [repeats] * CORES))
            row[f"triples_per_min_{CORES}_cores"] = CORES * repeats * BATCH / max(seconds) * 60
    return {"batch": BATCH, "repeats": repeats, "cores": CORES, "rows": rows}


def format_table(result: dict[str, Any]) -> str:
    cores = result.get("cores", CORES)
    lines = [f"{'embodiment':<12} {'M triples/min':>14} {'M FK/min':>9} {'triple / FK time':>17} "
             f"{f'M triples/min, {cores} cores':>24}"]
    for r in result["rows"]:
        lines.append(f"{r['embodiment']:<12} {r['triples_per_min'] / 1e6:>14.2f} {r['fk_per_min'] / 1e6:>9.2f} "
                     f"{r['cost_vs_fk']:>16.1f}x {r[f'triples_per_min_{cores}_cores'] / 1e6:>24.2f}")
    lines.append(f"(first three columns one core, batches of {result['batch']}; the last {cores} processes at once; "
                 f"target >= 5 M triples/min on 2 cores)")
    return "\n".join(lines)
