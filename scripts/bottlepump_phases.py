"""Diagnostic: how far a BottlePump episode gets - hold, press while held, release while held.

BottlePump succeeds on one complete stroke while the bottle is held (the task's docstring);
a success rate of 0 % says nothing about which phase fails. This runs an agent on the
evaluation seeds and prints, per episode, the first step the bottle was held, the deepest
press while held (fraction of travel), the stroke's last state (ready / started / pressed
/ interrupted / done) and how the episode ended; then the counts per phase. ``--trace N``
also prints the first N steps of each episode (agents with an intent decoder): per asked
patch its distance from the bottle's axis and height above the table (mm) and its
normal's z, the link chosen for it, where that link's chosen point is now (distance from
the axis, height, distance to the ask), then the press, the hold, the tilt and the links
touching the bottle.

    python scripts/bottlepump_phases.py --agent oracle --target Composite --episodes 6
    python scripts/bottlepump_phases.py --agent kite --target Composite --episodes 12 --seed 2000000
    python scripts/bottlepump_phases.py --agent kite --target Composite --episodes 1 --seed 2000002 --trace 60
"""

from __future__ import annotations

import argparse

import gymnasium as gym
import mujoco
import numpy as np

from kite_agents.evaluation.cli import agent_options
from kite_agents.interface import make_agent
from kite_envs.seeds import EVAL_SEED_START


def trace_line(env: gym.Env, agent, step: int, qpos: np.ndarray, info: dict) -> str:
    """One step of ``--trace``: the decoder's asked patches and chosen links against the bottle
    (``info`` of the step before the action, ``qpos`` the state the action was chosen in)."""
    embodiment = env.unwrapped.embodiment
    bottle = np.asarray(info["object_pos"], dtype=float)
    asked, chosen = agent.decoder.last_step
    present = embodiment.fk(np.asarray(qpos, dtype=float)[None])[0][0]
    body = np.asarray(embodiment.template.body_ids)
    parts = [f"step {step:3d}"]
    for patch, point in zip(asked, chosen):
        link = mujoco.mj_id2name(embodiment.model, mujoco.mjtObj.mjOBJ_BODY, int(body[point]))
        now = present[point]
        parts.append(f"ask r{1000 * np.hypot(*(patch[:2] - bottle[:2])):.0f} z{1000 * patch[2]:.0f} "
                     f"nz{patch[5]:+.1f} {link} now r{1000 * np.hypot(*(now[:2] - bottle[:2])):.0f} "
                     f"z{1000 * now[2]:.0f} off {1000 * np.linalg.norm(now - patch[:3]):.0f}")
    return " | ".join(parts)


def run(env: gym.Env, agent, seed: int, trace: int = 0) -> dict:
    """One episode of ``agent`` in ``env`` (both made once per run, reset per seed);
    ``trace``: print the first that many steps (:func:`trace_line`)."""
    obs, info = env.reset(seed=seed)
    agent.reset(seed)
    first_held, deepest, stroke, reason = None, 0.0, "ready", "time limit"
    for step in range(env.spec.max_episode_steps or 200):
        qpos = obs["qpos"]
        action = agent.act(obs)
        line = trace_line(env, agent, step, qpos, info) if step < trace else ""
        obs, _reward, terminated, truncated, info = env.step(action)
        if line:
            touching = sorted({name for name in info["contact_links"] if name})
            print(f"{line} | press {100 * info['pump_press']:.0f} % held {int(info['held'])} tilt "
                  f"{np.degrees(info['tilt']):.0f} deg touch {','.join(touching) or '-'}")
        if info["held"]:
            first_held = step if first_held is None else first_held
            deepest = max(deepest, float(info["pump_press"]))
        stroke = info["stroke"]
        if terminated or truncated:
            reason = "success" if info.get("is_success") else (info.get("failure") or "time limit")
            break
    return {"seed": seed, "first_held": first_held, "deepest_press_held": deepest, "stroke": stroke, "end": reason}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--agent", default="oracle")
    parser.add_argument("--target", default="Composite")
    parser.add_argument("--source", default="WujiHand")
    parser.add_argument("--episodes", type=int, default=6)
    parser.add_argument("--agent-opt", action="append", default=[], metavar="KEY=VALUE",
                        help="an agent option, as kite-eval's (a JSON value, else a string)")
    parser.add_argument("--trace", type=int, default=0, metavar="N",
                        help="print the first N steps of each episode (kite / oracle agents)")
    parser.add_argument("--seed", type=int, default=EVAL_SEED_START,
                        help="first seed (default the evaluation seeds'; 2000000 for the validation seeds)")
    args = parser.parse_args()
    env = gym.make(f"KITE/BottlePump-{args.target}-v0")
    agent = make_agent(args.agent, env, source=args.source, **agent_options(args.agent_opt))
    rows = [run(env, agent, args.seed + k, args.trace) for k in range(args.episodes)]
    env.close()
    for r in rows:
        print(f"seed {r['seed']}: held from step {r['first_held']}, deepest press while held "
              f"{100 * r['deepest_press_held']:.0f} %, stroke {r['stroke']}, ended: {r['end']}")
    held = sum(r["first_held"] is not None for r in rows)
    pressed = sum(r["deepest_press_held"] >= 0.8 for r in rows)
    done = sum(r["stroke"] == "done" for r in rows)
    print(f"{args.agent} BottlePump {args.source} -> {args.target}, {len(rows)} episodes: held {held}, "
          f"pressed >= 80 % while held {pressed}, stroke completed {done}")


if __name__ == "__main__":
    main()
