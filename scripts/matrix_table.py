"""Pool one agent's matrix cells from several results files into one table.

The matrix (every ordered pair of built-ins) is run a source at a time while the
policies of its (task, source) pairs are trained, so one agent's matrix cells lie in
several ``kite-eval`` results files (the grid's cells in its 100-episode file). This
takes every cell of ``--agent`` from the files given, the first ``--episodes`` seeds of
each (the matrix's 10 of a 100-episode grid cell: the same evaluation seeds), and prints
a Markdown table (per source -> target, per task pooled, overall) with Wilson 95 %
intervals, the agent version each cell was measured with, and how many of the
matrix's cells it covers.

    python scripts/matrix_table.py --agent kite --episodes 10 docs/bench/kite-grid-100.json \
        docs/bench/kite-matrix/*.json
    python scripts/matrix_table.py --agent retarget,physics_retarget,kite,oracle --episodes 10 \
        docs/bench/grid-table-100.json docs/bench/retarget-matrix/*-10.json docs/bench/kite-matrix-10.json \
        docs/bench/oracle-matrix-10.json --heatmap matrix.png

``--heatmap`` draws the pooled cells of every agent named, one panel per agent and task.
``--summary`` prints instead one row per agent, each task's cells pooled (the paper-shaped
table of the matrix):

    python scripts/matrix_table.py --summary --agent kite,oracle,physics_retarget,retarget,joint_bc,expert,random \
        docs/bench/kite-matrix-10.json docs/bench/oracle-matrix-10.json docs/bench/retarget-matrix-10.json \
        docs/bench/joint-bc-matrix-10.json docs/bench/floors-ceiling-matrix-10.json
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from kite_agents.evaluation.cells import matrix_cells
from kite_agents.evaluation.results import wilson_interval


def rate(successes: int, episodes: int) -> str:
    lo, hi = wilson_interval(successes, episodes)
    return f"{100 * successes / episodes:.0f} % [{100 * lo:.0f}-{100 * hi:.0f}] {successes}/{episodes}"


def collect(paths: list[Path], agent: str, episodes: int
            ) -> tuple[dict[tuple[str, str, str], list[bool]], dict[tuple[str, str, str], str]]:
    """Per matrix cell of ``agent``: the outcomes of its first ``episodes`` seeds and the
    agent version they were measured with (the first file holding the cell wins)."""
    wanted = {(cell.task, cell.source, cell.target) for cell in matrix_cells()}
    found: dict[tuple[str, str, str], list[bool]] = {}
    version: dict[tuple[str, str, str], str] = {}
    for path in paths:
        doc = json.loads(path.read_text())
        versions = {entry["name"]: entry["version"] for entry in doc["agents"]}
        for cell in doc["cells"]:
            key = (cell["task"], cell["source"], cell["target"])
            if cell["agent"] != agent or key not in wanted or key in found:
                continue
            kept = sorted(cell["episodes"], key=lambda e: e["seed"])[:episodes]
            if len(kept) == episodes:
                found[key] = [bool(e["success"]) for e in kept]
                version[key] = versions[agent]
    return found, version


def print_table(agent: str, found: dict[tuple[str, str, str], list[bool]], version: dict[tuple[str, str, str], str],
                episodes: int) -> None:
    wanted = {(cell.task, cell.source, cell.target) for cell in matrix_cells()}
    print(f"{agent}: {len(found)} of {len(wanted)} matrix cells, first {episodes} evaluation seeds each\n")
    print("| task | source → target | success | version |\n|---|---|---|---|")
    for key in sorted(found):
        print(f"| {key[0]} | {key[1]} → {key[2]} | {rate(sum(found[key]), len(found[key]))} | {version[key]} |")
    print("\n| pooled | cells | success |\n|---|---|---|")
    for task in sorted({k[0] for k in found}):
        outcomes = [o for k, v in found.items() if k[0] == task for o in v]
        print(f"| {task} | {sum(k[0] == task for k in found)} of {sum(k[0] == task for k in wanted)} | "
              f"{rate(sum(outcomes), len(outcomes))} |")
    outcomes = [o for v in found.values() for o in v]
    if outcomes:
        print(f"| all | {len(found)} of {len(wanted)} | {rate(sum(outcomes), len(outcomes))} |")
    print("\n| task | source | cells | success |\n|---|---|---|---|")
    for task, source in sorted({k[:2] for k in found}):
        outcomes = [o for k, v in found.items() if k[:2] == (task, source) for o in v]
        print(f"| {task} | {source} | {sum(k[:2] == (task, source) for k in found)} | "
              f"{rate(sum(outcomes), len(outcomes))} |")


def print_summary(rows: list[tuple[str, dict[tuple[str, str, str], list[bool]]]], episodes: int) -> None:
    """One row per agent: each task's cells pooled (successes and episodes summed), then all."""
    wanted = {(cell.task, cell.source, cell.target) for cell in matrix_cells()}
    tasks = sorted({k[0] for k in wanted})
    print(f"Matrix cells pooled per task, first {episodes} evaluation seeds of each cell; "
          "success [Wilson 95 %] successes/episodes (cells measured of the task's)\n")
    print("| agent | " + " | ".join(tasks) + " | all |\n|---|" + "---|" * (len(tasks) + 1))
    for agent, found in rows:
        entries = []
        for task in [*tasks, None]:
            keys = [k for k in found if task is None or k[0] == task]
            total = len(wanted) if task is None else sum(k[0] == task for k in wanted)
            outcomes = [o for k in keys for o in found[k]]
            measured = rate(sum(outcomes), len(outcomes)) if outcomes else "-"
            entries.append(measured if len(keys) == total else f"{measured} ({len(keys)} of {total})")
        print(f"| {agent} | " + " | ".join(entries) + " |")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("results", nargs="+", type=Path)
    parser.add_argument("--agent", default="kite", help="agent name, or several separated by commas")
    parser.add_argument("--episodes", type=int, default=10, help="first seeds taken from each cell")
    parser.add_argument("--heatmap", metavar="PNG", help="also draw the pooled cells: one panel per agent and task")
    parser.add_argument("--summary", action="store_true", help="one row per agent, each task's cells pooled")
    args = parser.parse_args()
    agents = [name.strip() for name in args.agent.split(",") if name.strip()]
    if args.summary:
        print_summary([(agent, collect(args.results, agent, args.episodes)[0]) for agent in agents], args.episodes)
        return
    cells = []
    for number, agent in enumerate(agents):
        found, version = collect(args.results, agent, args.episodes)
        if number:
            print()
        print_table(agent, found, version, args.episodes)
        versions = sorted(set(version.values()))
        if len(versions) > 1:
            print(f"\nnote: {agent}'s cells were measured with {len(versions)} versions ({', '.join(versions)})")
        cells += [{"agent": agent, "task": k[0], "source": k[1], "target": k[2],
                   "summary": {"rate": sum(v) / len(v)}} for k, v in found.items()]
    if args.heatmap:
        from kite_agents.evaluation import report

        doc = {"agents": [{"name": agent} for agent in agents], "cells": cells,
               "protocol": {"episodes_per_cell": args.episodes}}
        print(f"\nwrote {report.heatmap(doc, args.heatmap, blank='not measured yet, or not a cell')}")


if __name__ == "__main__":
    main()
