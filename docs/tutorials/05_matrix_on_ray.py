"""Tutorial 5: run the matrix on a Ray cluster (here a local Ray instance).

    python docs/tutorials/05_matrix_on_ray.py [--address auto] [--episodes 20]

On a cluster: ``ray start --head`` on one node, ``ray start --address HEAD:6379`` on the
others (same Python environment, kite-suite installed), then this script (or
``kite-eval --agent random --matrix --backend ray --address auto``) on the head node.
``--quick`` runs one task's slice of the matrix, one 20-step episode per cell.
"""

import argparse
from pathlib import Path

from kite_agents.evaluation import cli, read_results

parser = argparse.ArgumentParser()
parser.add_argument("--out", default="tutorial-out")
parser.add_argument("--address", help="Ray cluster address (default: start a local instance)")
parser.add_argument("--agent", default="random")
parser.add_argument("--episodes", type=int, default=20)
parser.add_argument("--quick", action="store_true", help="CI budget: CubePick's slice, one 20-step episode per cell")
args = parser.parse_args()

results = Path(args.out) / "matrix.json"
command = ["--agent", args.agent, "--matrix", "--backend", "ray", "--workers", "2", "--quiet",
           "--episodes", str(1 if args.quick else args.episodes), "--out", str(results), "--overwrite"]
if args.quick:  # env option recorded in the results: not the benchmark's settings
    command += ["--task", "CubePick", "--env-opt", "max_episode_steps=20"]
if args.address:
    command += ["--address", args.address]
assert cli.main(command) == 0
doc = read_results(results)
print(len(doc["cells"]), "cells,", sum(c["summary"]["episodes"] for c in doc["cells"]), "episodes on Ray; wall",
      round(doc["run"]["wall_s"]), "s")
