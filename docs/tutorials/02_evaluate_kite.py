"""Tutorial 2: evaluate KITE zero-shot on one grid cell with the shipped checkpoints.

    python docs/tutorials/02_evaluate_kite.py [--episodes 10]

The same as ``kite-eval --agent kite --task CubePick --source gripper --target allegro``.
"""

import argparse
from pathlib import Path

from kite_agents.evaluation import cli, read_results

parser = argparse.ArgumentParser()
parser.add_argument("--out", default="tutorial-out")
parser.add_argument("--episodes", type=int, default=10)
parser.add_argument("--quick", action="store_true", help="CI budget: 2 episodes")
args = parser.parse_args()

results = Path(args.out) / "kite-cubepick-allegro.json"
code = cli.main(["--agent", "kite", "--task", "CubePick", "--source", "gripper", "--target", "allegro",
                 "--episodes", str(2 if args.quick else args.episodes), "--workers", "0", "--quiet",
                 "--out", str(results), "--overwrite"])
assert code == 0
doc = read_results(results)  # checked against the results schema on every read
cell = doc["cells"][0]
print("kite on", cell["env_id"], "from", cell["source"], ":", cell["summary"]["successes"], "/",
      cell["summary"]["episodes"], "episodes; Wilson 95 %:", [round(x, 2) for x in cell["summary"]["wilson"]])
print("checkpoint sha256:", doc["agents"][0]["checkpoint"][:16], "...")
