"""Diagnostic: pi's error on recorded source demonstrations, fed the label's z_{t-1} or its own.

pi is trained with the previous frame's *label* as z_{t-1} (teacher forcing); at run time
it gets its own previous output. This replays pi over the clouds of the episodes its
training held out (the same 10 % of the first ``--demos`` episodes, seed 0, as
``kite-train policy``) both ways and prints, per frame of the episode (frames 0-11 one by
one, then 20-frame bins), the median patch error (mm, :func:`kite_agents.encoder.patch_error_mm`:
each label patch to its best-matching slot) and the share of frames whose number of
present patches differs from the label's. The clouds do not react to pi, so the
closed-loop figures show drift in pi's own loop, not the target robot's.

    python scripts/pi_closed_loop.py --task BottlePump --source WujiHand
"""

from __future__ import annotations

import argparse

import numpy as np
import torch

from kite_agents import train_policy
from kite_agents.canonical import empty_patches
from kite_agents.encoder import patch_error_mm
from kite_agents.kite import POLICY_POINTS
from kite_agents.models import load_encoder, load_policy
from kite_agents.policy import IntentPolicy
from kite_envs import demos


def frame_bin(t: int) -> str:
    if t < 12:
        return f"{t}"
    start = max(12, 20 * (t // 20))
    return f"{start}-{20 * (t // 20) + 19}"


@torch.no_grad()
def replay(policy: IntentPolicy, encoder, frames: train_policy.Frames, episodes: np.ndarray,
           rng: np.random.Generator) -> dict[str, dict[str, list[tuple[float, bool]]]]:
    """{"teacher-forced" | "closed loop": {frame bin: [(error mm, count differs), ...]}}."""
    out: dict[str, dict[str, list[tuple[float, bool]]]] = {"teacher-forced": {}, "closed loop": {}}
    for episode in episodes:
        z_own = encoder(torch.from_numpy(empty_patches((1,))))
        for t, i in enumerate(np.flatnonzero(frames.episode == episode)):
            pick = rng.choice(frames.points.shape[1], size=min(POLICY_POINTS, frames.points.shape[1]), replace=False)
            points = torch.from_numpy(frames.points[i, pick])[None]
            features = torch.from_numpy(frames.features[i, pick])[None]
            label = torch.from_numpy(frames.labels[i])[None]
            z_label = encoder(torch.from_numpy(frames.previous[i])[None])
            for mode, z_prev in (("teacher-forced", z_label), ("closed loop", z_own)):
                proposed = policy.patches(points, features, z_prev)
                differs = int((proposed[0, :, 7] > 0.5).sum()) != int((label[0, :, 7] > 0.5).sum())
                out[mode].setdefault(frame_bin(t), []).append((float(patch_error_mm(proposed, label)[0]), differs))
                if mode == "closed loop":
                    z_own = encoder(proposed)
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--task", default="BottlePump")
    parser.add_argument("--source", default="WujiHand")
    parser.add_argument("--demos", type=int, default=400, help="the demonstrations pi was trained on")
    args = parser.parse_args()
    encoder, _readout, digest = load_encoder()
    policy, _meta, _ = load_policy(args.task, args.source, digest, args.source, 0)
    frames = train_policy.demo_frames(demos.load_or_record(args.task, args.source, args.demos), max_episodes=args.demos)
    episodes = np.unique(frames.episode)
    held = train_policy.held_out_episodes(episodes, 0)
    result = replay(policy, encoder, frames, np.sort(held), np.random.default_rng(0))
    print(f"pi {args.task} from {args.source}, {len(held)} held-out episodes: median patch error (mm) / "
          f"frames with a different patch count")
    for mode, bins in result.items():
        cells = [f"{name}: {np.median([e for e, _ in rows]):.1f} / {100 * np.mean([d for _, d in rows]):.0f} %"
                 for name, rows in bins.items()]
        print(f"{mode:>15}  " + ", ".join(cells))


if __name__ == "__main__":
    main()
