"""Tutorial 1: make an environment, play an episode with the scripted expert, save a video.

    MUJOCO_GL=egl python docs/tutorials/01_first_environment.py [--out tutorial-out]
"""

import argparse
from pathlib import Path

import gymnasium as gym
import imageio.v2 as imageio

import kite_envs  # noqa: F401  (registers the KITE/... ids)

parser = argparse.ArgumentParser()
parser.add_argument("--out", default="tutorial-out")
parser.add_argument("--quick", action="store_true", help="CI budget (the same episode; a smaller video)")
args = parser.parse_args()

env = gym.make("KITE/CubePick-WujiHand-v0", render_mode="rgb_array")
obs, info = env.reset(seed=0)  # demonstration range; evaluation uses 10,000,000 and up
print("observation:", {k: v.shape for k, v in obs.items()}, "action:", env.action_space.shape)

expert = kite_envs.make_expert(env)  # privileged: it plans from the simulator's state
expert.reset(0)
frames, done = [env.render()], False
while not done:
    obs, reward, terminated, truncated, info = env.step(expert.act(obs))
    frames.append(env.render())
    done = terminated or truncated
print("success:", info["is_success"], "lift height (m):", round(float(info["lift_height"]), 3))

out = Path(args.out)
out.mkdir(parents=True, exist_ok=True)
video = out / "cubepick-wuji.mp4"
imageio.mimsave(video, frames[:: 2 if args.quick else 1], fps=env.metadata.get("render_fps", 20))
print("video:", video)
