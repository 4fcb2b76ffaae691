"""Diagnostic: `oracle` with its intent labels fed to the refinement exactly, bypassing R(z).

Separates what the readout R costs from what the decoder side costs: the same seeds run
once through R(z) (``--mode rz``, the `oracle` agent as shipped) and once with the labels
themselves as the patches to realise (``--mode exact``). Privileged, for development only.

    python scripts/oracle_exact_labels.py --task KeyboardPress --target AllegroHand --mode exact --episodes 10
"""

from __future__ import annotations

import argparse

import gymnasium as gym
import torch

import kite_envs
from kite_agents.interface import make_agent
from kite_envs.seeds import EVAL_SEED_START


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--task", required=True, choices=kite_envs.TASKS)
    parser.add_argument("--target", required=True)
    parser.add_argument("--mode", choices=("rz", "exact"), default="exact")
    parser.add_argument("--episodes", type=int, default=10)
    args = parser.parse_args()
    env = gym.make(f"KITE/{args.task}-{args.target}-v0")
    agent = make_agent("oracle", env)
    readout = agent.decoder.readout
    successes, failures = 0, []
    for seed in range(EVAL_SEED_START, EVAL_SEED_START + args.episodes):
        obs, info = env.reset(seed=seed)
        agent.reset(seed)
        step = 0
        if args.mode == "exact":
            labels = agent.source_labels(seed)
            agent.decoder.readout = lambda _z: torch.from_numpy(labels[min(step, len(labels) - 1)][None])
        else:
            agent.decoder.readout = readout
        done = False
        while not done:
            obs, _r, terminated, truncated, info = env.step(agent.act(obs))
            step += 1
            done = terminated or truncated
        successes += bool(info.get("is_success"))
        failures.append(info.get("failure"))
    print(f"{args.task}-{args.target} oracle ({args.mode}): {successes}/{args.episodes} on seeds from "
          f"{EVAL_SEED_START}; failures: {failures}")


if __name__ == "__main__":
    main()
