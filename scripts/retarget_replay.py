"""Replay retargeted demonstrations open loop and say, per episode, how each one ends.

``kite-baselines train retarget`` prints only the open-loop success rate of the
retargeted demonstrations it clones; this shows why they fail: per episode the seed, the
steps played, success, the task's failure reason, the target links that touched
anything, and the largest value reached by a numeric task-state key (``--peak``, e.g.
``key_press``, the fraction of its travel the deepest key went down; ``pump_press``), the
steps on which an info key was true (``--count``, e.g. ``held``) and an info key's value at
the last step (``--last``, e.g. ``stroke``).

    python scripts/retarget_replay.py --task KeyboardPress --source WujiHand --target ShadowHand \
        --episodes 5 --peak key_press
    python scripts/retarget_replay.py --task BottlePump --source ShadowHand --target AllegroHand \
        --episodes 5 --peak pump_press --count held --last stroke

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
    parser.add_argument("--count", metavar="KEY", help="info key: print on how many steps it was true")
    parser.add_argument("--last", metavar="KEY", help="info key: print its value at the last step")
    args = parser.parse_args()
    episodes = retarget.retargeted(args.task, args.source, args.target, args.demos)[:args.episodes]
    env = gym.make(f"KITE/{args.task}-{args.target}-v0")
    successes = 0
    for episode in episodes:
        touched: set[str] = set()
        seen: dict[str, Any] = {"steps": 0, "count": 0, "failure": None, "value": None}

        def observe(info: dict[str, Any]) -> None:
            if seen["steps"] == 0:  # the keys asked for, checked on the first step
                for key in (args.count, args.last):
                    if key and key not in info:
                        parser.error(f"--count/--last {key!r}: not an info key of {env.spec.id} "
                                     f"(it has {', '.join(sorted(info))})")
            touched.update(str(name) for name in np.asarray(info.get("contact_links", [])).ravel())
            seen["steps"] += 1
            seen["count"] += bool(args.count and info[args.count])
            seen.update(failure=info.get("failure"), value=info.get(args.last) if args.last else None)

        rollout = retarget.replay(env, episode.seed, episode.targets, observe=observe)
        successes += rollout.success
        text = (f"seed {episode.seed}: {len(rollout.frames.actions)} steps, success {rollout.success}, "
                f"failure {seen['failure'] or '-'}, touched {sorted(touched) or '-'}")
        if args.peak:
            if args.peak not in rollout.state:
                parser.error(f"--peak {args.peak!r}: not a numeric task-state key of {env.spec.id} "
                             f"(it has {', '.join(sorted(rollout.state))})")
            text += f", peak {args.peak} {float(np.max(rollout.state[args.peak])):.3f}"
        if args.count:
            text += f", {args.count} on {seen['count']} steps"
        if args.last:
            text += f", last {args.last} {seen['value']}"
        print(text)
    env.close()
    print(f"{successes}/{len(episodes)} succeeded open loop")


if __name__ == "__main__":
    main()
