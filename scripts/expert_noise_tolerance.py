"""How precisely a task's demonstrations ask to be followed: the scripted expert's success
when noise is injected into its executed wrist targets (:class:`kite_envs.demos.ActionNoise`,
the noise of a ``kite-demos --action-noise`` recording: a drifting offset of the given std
in m on the wrist's translations, 5 rad per m on its rotations, the hand joints clean).

A cloned policy (``joint_bc``) errs by millimetres; where its own expert fails at that
much noise, the clone cannot be expected to succeed.

    python scripts/expert_noise_tolerance.py --task BottlePump --robots WujiHand AllegroHand \
        --noise 0 0.001 0.003 0.005 --episodes 10

Seeds: the demonstration range from 0 (as ``kite-demos`` records). Prints a Markdown table.
"""

from __future__ import annotations

import argparse

import gymnasium as gym
from tqdm import tqdm

import kite_envs
from kite_envs import demos
from kite_agents.evaluation.results import wilson_interval


def success_under_noise(task: str, robot: str, sigma: float, episodes: int) -> int:
    """Successful expert episodes of seeds 0..episodes-1 with ``sigma`` m of wrist-target noise."""
    env = gym.make(f"KITE/{task}-{robot}-v0")
    expert = kite_envs.make_expert(env)
    wins = 0
    for seed in range(episodes):
        obs, info = env.reset(seed=seed)
        expert.reset()
        noise = demos.ActionNoise(sigma, seed, env.unwrapped.embodiment.clip) if sigma else None
        done = False
        while not done:
            action = expert.act(obs)
            obs, _, terminated, truncated, info = env.step(noise(action) if noise else action)
            done = terminated or truncated
        wins += bool(info["is_success"])
    env.close()
    return wins


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--task", required=True, choices=list(kite_envs.TASKS))
    parser.add_argument("--robots", nargs="+", required=True)
    parser.add_argument("--noise", nargs="+", type=float, default=[0.0, 0.001, 0.003, 0.005], help="std, m")
    parser.add_argument("--episodes", type=int, default=10)
    args = parser.parse_args()
    robots = [kite_envs.embodiments.canonical_name(r) for r in args.robots]
    rows = {}
    with tqdm(total=len(robots) * len(args.noise), desc="robot x noise") as bar:
        for robot in robots:
            for sigma in args.noise:
                rows[robot, sigma] = success_under_noise(args.task, robot, sigma, args.episodes)
                bar.update(1)
    n = args.episodes
    print(f"\n{args.task}: expert success with noise on its executed wrist targets (seeds 0-{n - 1})\n")
    print("| robot | " + " | ".join(f"{1000 * s:g} mm" for s in args.noise) + " |")
    print("|---|" + "---|" * len(args.noise))
    for robot in robots:
        cells = []
        for sigma in args.noise:
            k = rows[robot, sigma]
            lo, hi = wilson_interval(k, n)
            cells.append(f"{k}/{n} [{100 * lo:.0f}-{100 * hi:.0f} %]")
        print(f"| {robot} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
