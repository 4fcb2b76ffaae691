"""Measurement: what the robot's occlusion of the object costs KITE's intent policy pi.

pi is trained on clouds the *source* robot occludes; at test time the *target* robot
covers other parts of the object. For each grid cell this drives episodes on the
evaluation seeds - the source robot by its scripted expert, each target by ``oracle``
(the target moving as the source's intent asks, so it occludes where a working KITE
would) - and at every step runs pi twice, closed loop, each with its own z_{t-1}: on
the cloud the env observed and on the cloud of the same state with the robot removed
from view (:meth:`kite_envs.env.KiteEnv.point_cloud_without_robot`, a diagnostic that
touches neither the simulation nor the observation). Per robot it prints

- ``hidden``: the share of the object's camera hits the robot covers (mean over steps);
- ``shift``: median distance (mm) from pi's patches on the clear cloud to the nearest of
  its patches on the occluded cloud of the same state (centroids, best matching; steps
  where pi asks for contact on the clear cloud);
- ``same state``: the share of a target's steps at which every object body lies within
  :data:`SAME_STATE` of where it was at that step of the source episode of the same seed;
- ``err occ`` / ``err clear``: median patch error (mm) against the intent labels of the
  source expert's episode of the same seed (what ``oracle`` feeds the decoder), over the
  steps whose label has contacts and (target rows) whose state is the source's: the
  same object state seen past another robot.

The cost of the cross-embodiment shift is the target rows' ``shift`` and
``err occ - err clear`` against the source row's (pi is trained with occlusion
augmentation, :func:`kite_agents.pointnet.occlude`, which is meant to make both small).

    python scripts/occlusion_shift.py --task KeyboardPress --episodes 10
"""

from __future__ import annotations

import argparse
import warnings

import gymnasium as gym
import numpy as np
import torch

import kite_envs
from kite_agents.encoder import patch_error_mm
from kite_agents.evaluation.cells import GRID
from kite_agents.interface import make_agent
from kite_agents.kite import PolicyLoop
from kite_agents.models import load_encoder, load_policy
from kite_envs.seeds import EVAL_SEED_START

SAME_STATE = 0.005  # m: a target step counts as the source's state when every object body is this close


def object_bodies(model) -> np.ndarray:
    return np.array([b for b in range(model.nbody) if model.body(b).name.startswith("obj/")])


def run(env: gym.Env, driver, labels: np.ndarray, occluded: PolicyLoop, clear: PolicyLoop, seed: int,
        source_states: list[np.ndarray] | None) -> dict[str, list]:
    """One episode driven by ``driver``; per step pi's patches on both clouds, the label,
    the hidden share, the object bodies' positions and whether they are within
    :data:`SAME_STATE` of the source episode's at that step (``source_states``)."""
    base = env.unwrapped
    bodies = object_bodies(base.model)
    obs, _info = env.reset(seed=seed)
    driver.reset(seed)
    occluded.reset(seed)
    clear.reset(seed)
    clear_rng = np.random.default_rng(seed)
    out = {"occluded": [], "clear": [], "label": [], "hidden": [], "state": [], "same": []}
    for step in range(env.spec.max_episode_steps or 200):
        state = base.data.xpos[bodies].copy()
        out["state"].append(state)
        out["same"].append(source_states is None or (
            step < len(source_states) and np.abs(state - source_states[step]).max() < SAME_STATE))
        cloud = base.point_cloud_without_robot(clear_rng)
        out["occluded"].append(occluded.step(obs)[0])
        out["clear"].append(clear.step({"point_cloud": cloud.points, "point_features": cloud.features})[0])
        out["label"].append(torch.as_tensor(labels[min(step, len(labels) - 1)]))
        out["hidden"].append(1.0 - base.cloud_hits / max(cloud.hits, 1))
        obs, _r, terminated, truncated, _info = env.step(driver.act(obs))
        if terminated or truncated:
            break
    return out


def summary(steps: dict[str, list]) -> dict[str, float]:
    occ, clr, lab = (torch.stack(steps[k]) for k in ("occluded", "clear", "label"))
    asked = (clr[:, :, 7] > 0.5).any(1)  # steps where pi, seeing the clear cloud, asks for contact
    same = torch.as_tensor(np.array(steps["same"]))
    has_label = (lab[:, :, 7] > 0.5).any(1) & same
    # the clear cloud's patches as the reference: only slots it marks present count
    ref = clr[asked].clone()
    ref[..., 7] = (ref[..., 7] > 0.5).float()
    shift = patch_error_mm(occ[asked], ref) if asked.any() else torch.zeros(0)

    def median_error(patches: torch.Tensor) -> float:
        return float(patch_error_mm(patches[has_label], lab[has_label]).median()) if has_label.any() else float("nan")

    return {"hidden": 100.0 * float(np.mean(steps["hidden"])),
            "shift": float(shift.median()) if len(shift) else float("nan"),
            "same": 100.0 * float(same.float().mean()),
            "err_occ": median_error(occ), "err_clear": median_error(clr)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--task", action="append", choices=sorted({t for t, _, _ in GRID}),
                        help="grid task (repeatable; default: all three)")
    parser.add_argument("--episodes", type=int, default=10, help="episodes per robot (evaluation seeds)")
    args = parser.parse_args()
    if args.episodes < 1:
        parser.error("--episodes must be at least 1")
    warnings.simplefilter("ignore", UserWarning)  # the expert's planning notices
    encoder, _readout, encoder_digest = load_encoder()
    print("| task | robot (driver) | hidden % | shift mm | same state % | err occ mm | err clear mm |")
    print("|---|---|---|---|---|---|---|")
    for task in args.task or list(dict.fromkeys(t for t, _, _ in GRID)):
        source = next(s for t, s, _ in GRID if t == task)
        policy, _meta, _digest = load_policy(task, source, encoder_digest)
        occluded, clear = PolicyLoop(policy, encoder), PolicyLoop(policy, encoder)
        robots = [source] + [target for t, _, target in GRID if t == task]
        # per seed, from the source row: its object states and the intent labels of its episode
        source_states: dict[int, list[np.ndarray]] = {}
        source_labels: dict[int, np.ndarray] = {}
        for robot in robots:
            env = gym.make(f"KITE/{task}-{robot}-v0")
            if robot == source:
                driver, name = kite_envs.make_expert(env), "expert"
                labeller = make_agent("oracle", env, source=source)  # its sandbox replays this very expert
            else:
                driver, name = make_agent("oracle", env, source=source), "oracle"
            steps: dict[str, list] = {}
            for k in range(args.episodes):
                seed = EVAL_SEED_START + k
                if robot == source:
                    source_labels[seed] = labeller.source_labels(seed)
                episode = run(env, driver, source_labels[seed], occluded, clear, seed,
                              None if robot == source else source_states[seed])
                if robot == source:
                    source_states[seed] = episode["state"]
                for key, values in episode.items():
                    steps.setdefault(key, []).extend(values)
            env.close()
            s = summary(steps)
            print(f"| {task} | {robot} ({name}) | {s['hidden']:.0f} | {s['shift']:.1f} | {s['same']:.0f} | {s['err_occ']:.1f} "
                  f"| {s['err_clear']:.1f} |", flush=True)


if __name__ == "__main__":
    main()
