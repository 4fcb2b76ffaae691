"""Tutorial 4: write your own agent, evaluate it on the grid, submit it to a leaderboard.

    python docs/tutorials/04_your_own_agent.py [--episodes 100]

The agent here moves the wrist over the object's centroid and closes the hand: a
non-privileged agent (it reads only the observation). For ``kite-eval --workers N`` to
find an agent in its worker processes, register it from your package's pyproject.toml
(entry-point group ``kite_agents.agents``); in one process ``register_agent`` is enough.
"""

import argparse
import json
from pathlib import Path

import numpy as np

from kite_agents import register_agent
from kite_agents.evaluation import cli
from kite_leaderboard import site
from kite_leaderboard.submission import file, load_all, validate


class HoverAndClose:
    name = "hover_and_close"
    version = "1"
    checkpoint = None
    privileged = False

    def __init__(self, env, *, source=None):
        space = env.action_space
        self.low, self.high = space.low.astype(np.float64), space.high.astype(np.float64)
        self.steps = 0

    def reset(self, seed):
        self.steps = 0

    def act(self, observation):
        self.steps += 1
        real = observation["point_features"][:, 0] > 0
        centre = observation["point_cloud"][real].mean(axis=0)
        target = observation["qpos"].astype(np.float64).copy()
        target[:2] = centre[:2]  # wrist over the object ...
        target[2] = max(centre[2] + 0.15 - 0.002 * self.steps, centre[2] + 0.08)  # ... coming down slowly
        target[6:] = self.high[6:] if self.steps > 40 else self.low[6:]  # then close every hand joint
        return np.clip(target, self.low, self.high).astype(np.float32)


parser = argparse.ArgumentParser()
parser.add_argument("--out", default="tutorial-out")
parser.add_argument("--episodes", type=int, default=100)
parser.add_argument("--quick", action="store_true", help="CI budget: 10 episodes per cell (the leaderboard minimum)")
args = parser.parse_args()
out = Path(args.out)
out.mkdir(parents=True, exist_ok=True)

register_agent("hover_and_close", HoverAndClose)
results = out / "hover-grid.json"
assert cli.main(["--agent", "hover_and_close", "--grid", "--episodes", str(10 if args.quick else args.episodes),
                 "--workers", "0", "--quiet", "--out", str(results), "--overwrite"]) == 0

meta = out / "hover-meta.json"
meta.write_text(json.dumps({"method": "Hover and close", "authors": ["A. Tutorial"], "paper": None,
                            "code": "https://example.org/hover"}))
board = out / "leaderboard"
submission = validate(results, meta, filed=load_all(board))
print("filed:", file(submission, board))
for path in site.build(out / "leaderboard-site", load_all(board)):
    print("wrote", path)
