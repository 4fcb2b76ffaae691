"""Diagnostic: how far a CubePick episode gets - touch, pinch, lift, hold.

CubePick succeeds when the cube is 10 cm up and touched for 0.5 s (the task's docstring);
a success rate says nothing about which phase fails. This runs an agent on the evaluation
seeds and prints, per episode: the first step a robot link touched the cube, the first
step two links touched it from opposite sides (a pinch: contact normals more than 120
degrees apart), how far the cube was pushed across the table before that pinch (mm),
the highest lift (mm) and its step, the lift at the end, which links touched the cube at
its highest, the cube's start yaw (modulo its 90-degree symmetry, in [-45, 45)) and how
the episode ended; then the counts per phase, and the successes split by the yaw's sign
(a decoder that pinches a cube turned one way and not the other shows there). ``--trace N`` also
prints the first N steps of each episode: per asked patch its position relative to the
cube (mm, world axes) and normal, the link chosen for it, how far that link's chosen point
is from it in the commanded configuration and in the robot's present one (mm), and where
each touching link touches the cube (mm from its centre).

    python scripts/cubepick_phases.py --agent oracle --target WujiHand --episodes 6
    python scripts/cubepick_phases.py --agent oracle --target WujiHand --episodes 1 --trace 40
"""

from __future__ import annotations

import argparse

import gymnasium as gym
import mujoco
import numpy as np

from kite_agents.evaluation.cli import agent_options
from kite_agents.interface import make_agent
from kite_envs.seeds import EVAL_SEED_START


def pinched(info: dict) -> bool:
    """Two different links touching the cube with normals more than 120 degrees apart."""
    normals = np.asarray(info["contact_normals"])
    links = info["contact_links"]
    for i in range(len(links)):
        for j in range(i + 1, len(links)):
            if links[i] and links[j] and links[i] != links[j] and normals[i] @ normals[j] < -0.5:
                return True
    return False


def trace_line(env: gym.Env, agent, step: int, qpos: np.ndarray, action: np.ndarray, info: dict) -> str:
    """One step of ``--trace``: the decoder's asked patches and chosen links against the cube."""
    base = env.unwrapped
    embodiment, cube = base.embodiment, np.asarray(info["object_pos"], dtype=float)
    asked, chosen = agent.decoder.last_step
    commanded = embodiment.fk(np.asarray(action, dtype=float)[None])[0][0]
    present = embodiment.fk(np.asarray(qpos, dtype=float)[None])[0][0]
    body = np.asarray(embodiment.template.body_ids)
    mm = lambda v: ",".join(f"{1000 * x:.0f}" for x in v)  # noqa: E731
    parts = [f"step {step:3d}"]
    for patch, point in zip(asked, chosen):
        link = mujoco.mj_id2name(embodiment.model, mujoco.mjtObj.mjOBJ_BODY, int(body[point]))  # the robot's own ids
        parts.append(f"ask ({mm(patch[:3] - cube)}) n({','.join(f'{x:.1f}' for x in patch[3:6])}) {link} "
                     f"commanded {1000 * np.linalg.norm(commanded[point] - patch[:3]):.0f} "
                     f"now {1000 * np.linalg.norm(present[point] - patch[:3]):.0f}")
    touches = [f"{name}@({mm(p - cube)})" for name, p in
               zip(info["contact_links"], np.asarray(info["contact_points"]).reshape(-1, 3)) if name]
    return " | ".join(parts + ["touch " + (" ".join(touches) or "-")])


def run(env: gym.Env, agent, seed: int, trace: int = 0) -> dict:
    """One episode of ``agent`` in ``env`` (both made once per run, reset per seed);
    ``trace``: print the first that many steps (:func:`trace_line`)."""
    obs, info = env.reset(seed=seed)
    agent.reset(seed)
    start = np.asarray(info["object_pos"], dtype=float).copy()
    w, _x, _y, z = np.asarray(info["object_quat"], dtype=float)  # a turn about the vertical
    yaw = (np.degrees(2 * np.arctan2(z, w)) + 45.0) % 90.0 - 45.0
    first_touch = first_pinch = None
    pushed = 0.0
    best = (-1.0, None, ())
    reason = "time limit"
    for step in range(env.spec.max_episode_steps or 200):
        action = agent.act(obs)
        if step < trace:
            print(trace_line(env, agent, step, obs["qpos"], action, info))
        obs, _reward, terminated, truncated, info = env.step(action)
        links = tuple(sorted({name for name in info["contact_links"] if name}))
        if links and first_touch is None:
            first_touch = step
        if first_pinch is None:
            pushed = max(pushed, float(np.linalg.norm(np.asarray(info["object_pos"])[:2] - start[:2])))
            if pinched(info):
                first_pinch = step
        lift = float(info["lift_height"])
        if lift > best[0]:
            best = (lift, step, links)
        if terminated or truncated:
            reason = "success" if info.get("is_success") else (info.get("failure") or "time limit")
            break
    return {"seed": seed, "yaw": yaw, "first_touch": first_touch, "first_pinch": first_pinch,
            "pushed_mm": 1000 * pushed, "max_lift_mm": 1000 * best[0], "max_lift_step": best[1], "links_at_max": best[2],
            "end_lift_mm": 1000 * float(info["lift_height"]), "end": reason}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--agent", default="oracle")
    parser.add_argument("--target", default="WujiHand")
    parser.add_argument("--source", default="Gripper")
    parser.add_argument("--episodes", type=int, default=6)
    parser.add_argument("--agent-opt", action="append", default=[], metavar="KEY=VALUE",
                        help="an agent option, as kite-eval's (a JSON value, else a string)")
    parser.add_argument("--first-seed", type=int, default=EVAL_SEED_START)
    parser.add_argument("--trace", type=int, default=0, metavar="N",
                        help="print the first N steps of each episode (kite / oracle agents)")
    args = parser.parse_args()
    env = gym.make(f"KITE/CubePick-{args.target}-v0")
    agent = make_agent(args.agent, env, source=args.source, **agent_options(args.agent_opt))
    rows = [run(env, agent, args.first_seed + k, args.trace) for k in range(args.episodes)]
    env.close()
    for r in rows:
        print(f"seed {r['seed']}: yaw {r['yaw']:+.0f} deg, touch {r['first_touch']}, pinch {r['first_pinch']}, pushed "
              f"{r['pushed_mm']:.0f} mm before the pinch, max lift {r['max_lift_mm']:.0f} mm at step "
              f"{r['max_lift_step']} by {', '.join(r['links_at_max']) or 'nothing'}, end lift "
              f"{r['end_lift_mm']:.0f} mm, ended: {r['end']}")
    touched = sum(r["first_touch"] is not None for r in rows)
    pinches = sum(r["first_pinch"] is not None for r in rows)
    lifted = sum(r["max_lift_mm"] >= 100 for r in rows)
    done = sum(r["end"] == "success" for r in rows)
    print(f"{args.agent} CubePick {args.source} -> {args.target}, {len(rows)} episodes: touched {touched}, "
          f"pinched {pinches}, lifted >= 10 cm {lifted}, succeeded {done}")
    for name, turned_up in ((">= 0", True), ("< 0", False)):
        side = [r for r in rows if (r["yaw"] >= 0) == turned_up]
        print(f"  cube yaw {name}: succeeded {sum(r['end'] == 'success' for r in side)} of {len(side)}")


if __name__ == "__main__":
    main()
