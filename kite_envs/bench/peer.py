"""Against a peer: Gymnasium-Robotics ``HandManipulateBlock-v1`` (the Shadow hand and a block).

The peer's environment code needs an older MuJoCo and NumPy (about 3.2.7 and < 2.3), so it
runs in its own virtual environment, made on first use under ``$KITE_PEER_VENV`` (default
``~/.cache/kite-suite/peer-venv``) with pip; if that fails the section reports why and
is skipped. Both sides are measured the same way: random actions from a fixed generator,
env steps per second, and the raw-physics ceiling of the same compiled model (the
recorded controls replayed with bare ``mj_step`` x substeps). Ours is
``KITE/CubePick-ShadowHand-v0`` - the same hand model - at the peer's timestep (2 ms) and
substeps (20), point clouds on.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

import gymnasium as gym
import mujoco
import numpy as np

from kite_envs.bench.envs import StepRecorder

PEER_REQUIREMENTS = ["mujoco==3.2.7", "numpy<2.3", "gymnasium-robotics>=1.3,<1.5"]
PEER_ENV = "HandManipulateBlock-v1"
OURS = "KITE/CubePick-ShadowHand-v0"

_CHILD = r"""
import json, sys, time, warnings
warnings.filterwarnings("ignore")
import numpy as np, mujoco, gymnasium as gym, gymnasium_robotics
gym.register_envs(gymnasium_robotics)
steps = int(sys.argv[1])
env = gym.make("HandManipulateBlock-v1")
env.reset(seed=0)
env.action_space.seed(0)
u = env.unwrapped
model, data = u.model, u.data
states, ctrls, elapsed = [], [], 0.0
spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
buf = np.empty(mujoco.mj_stateSize(model, spec))
for _ in range(steps):
    action = env.action_space.sample()
    mujoco.mj_getState(model, data, buf, spec); states.append(buf.copy())
    tic = time.perf_counter()
    _, _, terminated, truncated, _ = env.step(action)
    elapsed += time.perf_counter() - tic
    ctrls.append(data.ctrl.copy())
    if terminated or truncated:
        env.reset()
replay = mujoco.MjData(model)
raw = 0.0
for state, ctrl in zip(states, ctrls):
    mujoco.mj_setState(model, replay, state, spec); replay.ctrl[:] = ctrl
    tic = time.perf_counter(); mujoco.mj_step(model, replay, nstep=u.n_substeps); raw += time.perf_counter() - tic
print(json.dumps({"env_steps_per_s": steps / elapsed, "raw_physics_steps_per_s": steps / raw,
                  "timestep": model.opt.timestep, "substeps": u.n_substeps, "mujoco": mujoco.__version__,
                  "numpy": np.__version__}))
"""


def peer_venv() -> Path:
    return Path(os.environ.get("KITE_PEER_VENV", Path.home() / ".cache" / "kite-suite" / "peer-venv"))


def _ensure_venv() -> Path:
    venv = peer_venv()
    python = venv / "bin" / "python"
    if not python.exists():
        subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True, timeout=300)
        subprocess.run([str(python), "-m", "pip", "install", "-q", *PEER_REQUIREMENTS], check=True, timeout=900,
                       capture_output=True, text=True)  # (pip's output reaches the report only on failure)
    return python


def ours(steps: int, substeps: int = 20) -> dict[str, Any]:
    env = gym.make(OURS, substeps=substeps)
    u = env.unwrapped
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    low, high = env.action_space.low, env.action_space.high
    cloud_rng = np.random.default_rng(0)
    recorder = StepRecorder(u.model, u.data, {  # each replayed right after its live step
        "raw": lambda m, d: mujoco.mj_step(m, d, nstep=substeps),
        "fwd": mujoco.mj_fwdPosition,
        "fwd_cloud": lambda m, d: (mujoco.mj_fwdPosition(m, d), u.caster.point_cloud(d, cloud_rng))})
    for _ in range(steps):
        _, _, terminated, truncated, _ = recorder.step(env, rng.uniform(low, high).astype(np.float32))
        if terminated or truncated:
            env.reset()
    raw = recorder.reference_seconds["raw"]
    cloud = recorder.reference_seconds["fwd_cloud"] - recorder.reference_seconds["fwd"]
    env.close()
    return {"env_steps_per_s": steps / recorder.step_seconds, "raw_physics_steps_per_s": steps / raw,
            "point_cloud_ms": 1e3 * cloud / steps,
            "env_steps_per_s_less_point_cloud": steps / (recorder.step_seconds - cloud),
            "timestep": u.model.opt.timestep, "substeps": substeps, "mujoco": mujoco.__version__,
            "numpy": np.__version__}


def _median(runs: list[dict[str, Any]]) -> dict[str, Any]:
    out = dict(runs[0])
    for key in ("env_steps_per_s", "raw_physics_steps_per_s", "point_cloud_ms", "env_steps_per_s_less_point_cloud"):
        if key in out:
            out[key] = float(np.median([r[key] for r in runs]))
    return out


def run(quick: bool = False, rounds: int | None = None) -> dict[str, Any]:
    """Interleaved rounds of peer then ours; ratios are medians of the per-round ratios, so
    the machine's drift between rounds cancels (it drifts by 30 % or more)."""
    rounds = rounds or (3 if quick else 5)
    steps = 200 if quick else 600
    result: dict[str, Any] = {"ours": OURS, "peer": PEER_ENV, "rounds": rounds}
    peer_runs, our_runs = [], []
    for _ in range(rounds):
        try:
            python = _ensure_venv()
            out = subprocess.run([str(python), "-c", _CHILD, str(steps)], check=True, capture_output=True,
                                 text=True, timeout=900)
            peer_runs.append(json.loads(out.stdout.strip().splitlines()[-1]))
        except (subprocess.SubprocessError, OSError, ValueError, IndexError) as err:
            detail = getattr(err, "stderr", "") or ""
            result["skipped"] = f"peer environment unavailable ({type(err).__name__}: {err} {detail[-300:]})".strip()
            return result
        our_runs.append(ours(steps, substeps=int(peer_runs[-1]["substeps"])))
    result["peer_figures"], result["our_figures"] = _median(peer_runs), _median(our_runs)
    def ratio(ours_key: str, peer_key: str) -> float:
        return float(np.median([o[ours_key] / p[peer_key] for o, p in zip(our_runs, peer_runs)]))

    result["env_speed_ratio"] = ratio("env_steps_per_s", "env_steps_per_s")
    result["env_speed_ratio_less_point_cloud"] = ratio("env_steps_per_s_less_point_cloud", "env_steps_per_s")
    result["raw_physics_ratio"] = ratio("raw_physics_steps_per_s", "raw_physics_steps_per_s")
    result["env_speed_ratio_all_rounds"] = [o["env_steps_per_s"] / p["env_steps_per_s"]
                                            for o, p in zip(our_runs, peer_runs)]
    return result


def format_table(r: dict[str, Any]) -> str:
    if "skipped" in r:
        return f"skipped: {r['skipped']}"
    lines = [f"{'':<32}{'env st/s':>10}{'raw st/s':>10}{'env/raw':>9}  versions"]
    for label, key in ((r["peer"], "peer_figures"), (r["ours"] + " (point clouds on)", "our_figures")):
        f = r[key]
        lines.append(f"{label:<32}{f['env_steps_per_s']:>10.0f}{f['raw_physics_steps_per_s']:>10.0f}"
                     f"{f['env_steps_per_s'] / f['raw_physics_steps_per_s']:>9.2f}  mujoco {f['mujoco']}, "
                     f"numpy {f['numpy']}")
    ours_f = r["our_figures"]
    lines.append(f"ours / peer env steps/s: {r['env_speed_ratio']:.2f}x (timestep "
                 f"{ours_f['timestep']} s, {ours_f['substeps']} substeps, random actions, "
                 f"median of {r['rounds']} interleaved rounds' ratios, each round "
                 f"{', '.join(f'{x:.2f}' for x in r['env_speed_ratio_all_rounds'])}); "
                 f"raw physics ours / peer {r['raw_physics_ratio']:.2f}x")
    lines.append(f"our point cloud costs {ours_f['point_cloud_ms']:.2f} ms per step (replayed on the same states); "
                 f"without it ours / peer would be {r['env_speed_ratio_less_point_cloud']:.2f}x (the peer has no "
                 f"point cloud)")
    return "\n".join(lines)
