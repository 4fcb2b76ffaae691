"""Diagnostic: how much each of the labels' rules changes a source's demonstrations.

For every (task, source) given, over its first ``--demos`` ``kite-demos`` episodes
(recorded on the spot if missing, as ``kite-train policy`` does), prints the share of
frames (and episodes) whose intent labels differ

* between ``let_up="all"`` and ``"presses"`` (:func:`kite_agents.labels.pushed`), and
* with the settled-grasp aim (:data:`kite_agents.labels.SETTLED_COS`) against without it,

and, for the pinch the approach aims at under each aim, the medians of its two contacts'
heights above the object's centre (mm) and of how far its normals are from opposing
(degrees).

    python scripts/label_rules.py CubePick:Gripper CubePick:WujiHand BottlePump:WujiHand
"""

from __future__ import annotations

import argparse
from unittest import mock

import numpy as np

from kite_agents import labels
from kite_envs import demos

NO_SETTLED_AIM = -2.0  # below any cosine: no frame counts as settled


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("pairs", nargs="+", metavar="TASK:SOURCE")
    parser.add_argument("--demos", type=int, default=400)
    args = parser.parse_args()
    for pair in args.pairs:
        task, source = pair.split(":")
        dataset = demos.load_or_record(task, source, args.demos)
        changed = {"let_up": [0, 0], "settled": [0, 0]}  # frames, episodes
        frames = 0
        geometry: dict[str, list[list[float]]] = {"first squeeze": [], "settled": []}
        for i, episode in enumerate(dataset.iterate_episodes()):
            if i >= args.demos:
                break
            info = episode.infos
            patches = labels.frame_patches(info["contact_points"], info["contact_normals"], info["contact_count"])
            base = labels.episode_labels(patches)
            with mock.patch.object(labels, "SETTLED_COS", NO_SETTLED_AIM):
                unsettled = labels.episode_labels(patches)
                first = labels.grasp_aim(patches)
            for rule, other in (("let_up", labels.episode_labels(patches, "all")), ("settled", unsettled)):
                differ = np.abs(base - other).reshape(len(base), -1).max(axis=1) > 1e-9
                changed[rule][0] += int(differ.sum())
                changed[rule][1] += int(differ.any())
            frames += len(base)
            for name, frame in (("first squeeze", first), ("settled", labels.grasp_aim(patches))):
                if frame is None:
                    continue
                present = patches[frame][patches[frame, :, 7] > 0.5]
                heights = 1000 * (present[:2, 2] - info["object_pos"][frame, 2])
                apart = np.degrees(np.arccos(np.clip(labels.opposition(patches[frame]), -1.0, 1.0)))
                geometry[name].append([*np.sort(heights)[::-1][:2], 180.0 - apart])
        episodes = min(args.demos, dataset.total_episodes)
        print(f"{task} from {source} ({episodes} episodes, {frames} frames):")
        for rule, title in (("let_up", "let_up all vs presses"), ("settled", "settled aim vs first squeeze")):
            n, e = changed[rule]
            print(f"  {title}: {n} frames differ ({100 * n / frames:.1f} %), in {e} episodes")
        for name, rows in geometry.items():
            if rows:
                med = np.median(np.array(rows), axis=0)
                print(f"  aimed pinch, {name}: contacts {med[0]:.1f} / {med[1]:.1f} mm above the centre, "
                      f"normals {med[2]:.0f} deg from opposing ({len(rows)} episodes)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
