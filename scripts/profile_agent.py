"""Where an agent's time goes: one episode timed, then profiled, and the agent time of results files.

    python scripts/profile_agent.py --agent kite --task CubePick --source Gripper --target WujiHand
    python scripts/profile_agent.py --results docs/bench/grid-table-100.json   # agent seconds per agent

The first form runs the episode of ``--seed`` twice: once timed (agent and environment ms
per step, no profiler), then under ``cProfile``, printing the ``--top`` functions by
cumulative time. The second sums ``agent_ms_per_step * length`` over every episode of
each agent in the files: the agent's share of what the evaluation cost.
"""

from __future__ import annotations

import argparse
import cProfile
import collections
import json
import pstats
import time
from pathlib import Path


def run_episode(env, agent, seed: int) -> tuple[int, float, float, bool]:
    """(steps, agent seconds, env seconds, success) of one episode."""
    obs, info = env.reset(seed=seed)
    agent.reset(seed)
    steps, agent_s, env_s, done = 0, 0.0, 0.0, False
    while not done:
        tic = time.perf_counter()
        action = agent.act(obs)
        mid = time.perf_counter()
        obs, _reward, terminated, truncated, info = env.step(action)
        agent_s, env_s = agent_s + mid - tic, env_s + time.perf_counter() - mid
        steps, done = steps + 1, terminated or truncated
    return steps, agent_s, env_s, bool(info.get("is_success", False))


def agent_seconds(paths: list[Path]) -> dict[str, float]:
    """agent name -> sum of agent_ms_per_step * length over its episodes, seconds."""
    total: dict[str, float] = collections.defaultdict(float)
    for path in paths:
        for cell in json.loads(path.read_text())["cells"]:
            for episode in cell["episodes"]:
                if episode.get("agent_ms_per_step") is not None:
                    total[cell["agent"]] += episode["agent_ms_per_step"] * episode["length"] / 1e3
    return dict(total)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--agent", default="kite")
    parser.add_argument("--task", default="CubePick")
    parser.add_argument("--source", default="Gripper")
    parser.add_argument("--target", default="WujiHand")
    parser.add_argument("--seed", type=int, default=10_000_000, help="episode seed (default: the first evaluation seed)")
    parser.add_argument("--top", type=int, default=25, help="functions printed from the profile")
    parser.add_argument("--results", nargs="+", type=Path, help="instead: agent seconds in these results files")
    args = parser.parse_args()
    if args.results:
        for name, seconds in sorted(agent_seconds(args.results).items()):
            print(f"{name}: {seconds:,.0f} agent-seconds")
        return

    import gymnasium as gym

    import kite_envs  # noqa: F401 - registers the environments
    from kite_agents.interface import make_agent

    env = gym.make(f"KITE/{args.task}-{args.target}-v0")
    agent = make_agent(args.agent, env, source=args.source)
    steps, agent_s, env_s, success = run_episode(env, agent, args.seed)
    print(f"{args.agent} {args.task} {args.source} -> {args.target}, seed {args.seed}: {steps} steps, "
          f"agent {1e3 * agent_s / steps:.1f} ms/step, env {1e3 * env_s / steps:.1f} ms/step, success {success}")
    profile = cProfile.Profile()
    profile.runcall(run_episode, env, agent, args.seed)
    pstats.Stats(profile).sort_stats("cumulative").print_stats(args.top)


if __name__ == "__main__":
    main()
