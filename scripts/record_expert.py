"""Record scripted-expert episodes as an mp4 and a PNG strip of frames.

    MUJOCO_GL=egl python scripts/record_expert.py --task CubePick --embodiment WujiHand --seed 0
    MUJOCO_GL=egl python scripts/record_expert.py --all        # one episode per task on two robots (ALL_CELLS)

Writes ``docs/media/<Task>-<Embodiment>.mp4`` and ``...-strip.png`` (6 frames spread
over the episode). Needs the ``render`` extra (imageio, imageio-ffmpeg).
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

import gymnasium as gym  # noqa: E402
import imageio.v3 as iio  # noqa: E402
import numpy as np  # noqa: E402

import kite_envs  # noqa: E402

#: ``--all``: per task, a source and a target of the paper's transfer settings
ALL_CELLS = (("CubePick", "Gripper"), ("CubePick", "WujiHand"), ("KeyboardPress", "WujiHand"),
             ("KeyboardPress", "Composite"), ("BottlePump", "WujiHand"), ("BottlePump", "Composite"))


def record(task: str, embodiment: str, seed: int, out: Path, strip_frames: int = 6,
           size: tuple[int, int] = (240, 320)) -> tuple[Path, Path, bool]:
    env = gym.make(f"KITE/{task}-{embodiment}-v0", render_mode="rgb_array", render_height=size[0],
                   render_width=size[1])
    expert = kite_envs.make_expert(env)
    obs, info = env.reset(seed=seed)
    expert.reset()
    frames = [env.render()]
    done = False
    while not done:
        obs, _, terminated, truncated, info = env.step(expert.act(obs))
        frames.append(env.render())
        done = terminated or truncated
    for _ in range(10):  # linger on the final state
        frames.append(frames[-1])
    env.close()
    out.mkdir(parents=True, exist_ok=True)
    video = out / f"{task}-{embodiment}.mp4"
    iio.imwrite(video, np.stack(frames), fps=20, codec="libx264")
    picks = np.linspace(0, len(frames) - 11, strip_frames).astype(int)
    strip = out / f"{task}-{embodiment}-strip.png"
    iio.imwrite(strip, np.concatenate([frames[i] for i in picks], axis=1))
    return video, strip, bool(info["is_success"])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--task", default="CubePick", choices=list(kite_envs.TASKS))
    parser.add_argument("--embodiment", default="Gripper")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--all", action="store_true", help="every task on two robots: " + ", ".join(f"{t}-{e}" for t, e in ALL_CELLS))
    parser.add_argument("--out", default="docs/media")
    args = parser.parse_args()
    jobs = list(ALL_CELLS) if args.all else [(args.task, args.embodiment)]
    for task, embodiment in jobs:
        video, strip, success = record(task, embodiment, args.seed, Path(args.out))
        print(f"{task}-{embodiment} seed {args.seed}: success={success}  {video}  {strip}")


if __name__ == "__main__":
    main()
