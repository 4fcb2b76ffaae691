"""Replay retargeted demonstrations open loop and say, per episode, how each one ends.

``kite-baselines train retarget`` prints only the open-loop success rate of the
retargeted demonstrations it clones; this shows why they fail: per episode the seed, the
steps played, success, the task's failure reason, the target links that touched
anything, and the largest value reached by a numeric task-state key (``--peak``, e.g.
``key_press``, the fraction of its travel the deepest key went down; ``pump_travel``).

    python scripts/retarget_replay.py --task KeyboardPress --source WujiHand --target ShadowHand \
        --episodes 5 --peak key_press

The retargeting is cached per (task, source, target) under ``$KITE_DATA_DIR/retargeted/``
(shared with training, so a trained cell replays at once).
"""

from __future__ import annotations

import argparse
from typing import Any

import gymnasium as gym
import numpy as np

from kite_baselines import retarget


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--task", required=True)
    parser.add_argument("--source", required=True)
    parser.add_argument("--target", required=True)
    parser.add_argument("--episodes", type=int, default=5, help="the first N of the 40 retargeted demonstrations")
    parser.add_argument("--demos", type=int, default=40, help="demonstrations retargeted (the baselines' 40)")
    parser.add_argument("--peak", metavar="KEY", help="numeric info key whose largest value to print")
    args = parser.parse_args()
    episodes = retarget.retargeted(args.task, args.source, args.target, args.demos)[:args.episodes]
    env = gym.make(f"KITE/{args.task}-{args.target}-v0")
    successes = 0
    for episode in episodes:
        touched: set[str] = set()
        last: dict[str, Any] = {}

        def observe(info: dict[str, Any]) -> None:
            touched.update(str(name) for name in np.asarray(info.get("contact_links", [])).ravel())
            last.update(failure=info.get("failure"))

        rollout = retarget.replay(env, episode.seed, episode.targets, observe=observe)
        successes += rollout.success
        text = (f"seed {episode.seed}: {len(rollout.frames.actions)} steps, success {rollout.success}, "
                f"failure {last['failure'] or '-'}, touched {sorted(touched) or '-'}")
        if args.peak:
            text += f", peak {args.peak} {float(np.max(rollout.state[args.peak])):.3f}"
        print(text)
    env.close()
    print(f"{successes}/{len(episodes)} succeeded open loop")


if __name__ == "__main__":
    main()
