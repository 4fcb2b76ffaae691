"""``kite-bench synthetic``: decoder training triples per minute, beside batched FK alone.

For every built-in, :class:`kite_agents.synthetic.SyntheticIntents` draws batches of
4096 triples (sampling, FK, patches, masks, targets) on one core, and the same run times
the embodiment's batched FK of those configurations alone: the ratio is what the
sampling, masking and patch building around FK cost. Target (the KITE-agent issue):
>= 5 M triples per minute on 2 cores.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

import kite_envs
from kite_agents.synthetic import SyntheticIntents

BATCH = 4096


def run(quick: bool = False) -> dict[str, Any]:
    repeats = 2 if quick else 8
    rows = []
    for name in kite_envs.embodiments.names():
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
    return {"batch": BATCH, "repeats": repeats, "rows": rows}


def format_table(result: dict[str, Any]) -> str:
    lines = [f"{'embodiment':<12} {'M triples/min':>14} {'M FK/min':>9} {'triple / FK time':>17}"]
    for r in result["rows"]:
        lines.append(f"{r['embodiment']:<12} {r['triples_per_min'] / 1e6:>14.2f} {r['fk_per_min'] / 1e6:>9.2f} "
                     f"{r['cost_vs_fk']:>16.1f}x")
    lines.append(f"(one core, batches of {result['batch']}; target >= 5 M triples/min on 2 cores)")
    return "\n".join(lines)
