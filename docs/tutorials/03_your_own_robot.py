"""Tutorial 3: train a KITE decoder for your own robot from its URDF and run KITE on it zero-shot.

    python docs/tutorials/03_your_own_robot.py [--urdf my_hand.urdf --root-link palm]

Without ``--urdf`` it writes the three-finger example hand of the tests. The decoder is
trained from the robot's kinematic model alone (no demonstration of it), against the
shipped contact encoder; the shipped CubePick policy (from the Gripper) then drives it.
Checkpoints go to ``$KITE_DATA_DIR/checkpoints`` (here a folder under ``--out``).
"""

import argparse
import os
from pathlib import Path

parser = argparse.ArgumentParser()
parser.add_argument("--out", default="tutorial-out")
parser.add_argument("--urdf")
parser.add_argument("--root-link")
parser.add_argument("--steps", type=int, default=4000, help="decoder training steps")
parser.add_argument("--episodes", type=int, default=10)
parser.add_argument("--quick", action="store_true", help="CI budget: 60 steps, 1 episode")
args = parser.parse_args()
out = Path(args.out).resolve()
out.mkdir(parents=True, exist_ok=True)
os.environ["KITE_DATA_DIR"] = str(out / "kite-data")  # before kite_agents reads it

import kite_envs  # noqa: E402
from kite_agents import train_cli  # noqa: E402
from kite_agents.evaluation import cli, read_results  # noqa: E402
from kite_envs.embodiments.examples import three_finger_urdf  # noqa: E402

urdf = Path(args.urdf) if args.urdf else three_finger_urdf(out)
robot = kite_envs.register_embodiment(urdf, root_link=args.root_link)
print("robot:", robot.name, robot.num_joints, "joints,", len(robot.template), "template points")

train = ["decoders", "--embodiment-file", str(urdf), "--steps", str(60 if args.quick else args.steps)]
if args.root_link:
    train += ["--root-link", args.root_link]
if args.quick:
    train += ["--report-samples", "0"]
assert train_cli.main(train) == 0

results = out / "kite-on-my-robot.json"
assert cli.main(["--agent", "kite", "--task", "CubePick", "--source", "gripper", "--target-file", str(urdf),
                 "--episodes", str(1 if args.quick else args.episodes), "--workers", "0", "--quiet",
                 "--out", str(results), "--overwrite"]) == 0
cell = read_results(results)["cells"][0]
print("kite zero-shot on", robot.name, ":", cell["summary"]["successes"], "/", cell["summary"]["episodes"])
