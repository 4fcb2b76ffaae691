"""Against a peer: Gymnasium-Robotics ``HandManipulateBlock-v1`` (the Shadow hand and a block).

The peer's environment code needs an older MuJoCo and NumPy (about 3.2.7 and < 2.3), so it
runs in its own virtual environment, made on first use under ``$KITE_PEER_VENV`` (default
``~/.cache/kite-suite/peer-venv``) with pip; if that fails the section reports why and
is skipped. Both sides are measured the same way: random actions from a fixed generator,
env steps per second, and the raw-physics ceiling of the same compiled model (each step's
controls replayed from its start state with bare ``mj_step`` x substeps, right after it).
The peer runs as a server process; the two sides alternate chunks of steps. Ours is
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
env = gym.make("HandManipulateBlock-v1")
env.reset(seed=0)
env.action_space.seed(0)
u = env.unwrapped
model, data = u.model, u.data
spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
start = np.empty(mujoco.mj_stateSize(model, spec))
replay = mujoco.MjData(model)
print(json.dumps({"timestep": model.opt.timestep, "substeps": u.n_substeps, "mujoco": mujoco.__version__,
                  "numpy": np.__version__}), flush=True)
for line in sys.stdin:  # "<n>": step n times, answer the seconds; each step's raw physics replayed right after it
    elapsed = raw = 0.0
    for _ in range(int(line)):
        action = env.action_space.sample()
        mujoco.mj_getState(model, data, start, spec)
        tic = time.perf_counter()
        _, _, terminated, truncated, _ = env.step(action)
        elapsed += time.perf_counter() - tic
        mujoco.mj_setState(model, replay, start, spec); replay.ctrl[:] = data.ctrl
        tic = time.perf_counter(); mujoco.mj_step(model, replay, nstep=u.n_substeps); raw += time.perf_counter() - tic
        if terminated or truncated:
            env.reset()
    print(json.dumps({"step": elapsed, "raw": raw}), flush=True)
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


class _Ours:
    """Our side: ``KITE/CubePick-ShadowHand-v0`` at the peer's substeps under random actions,
    stepped in chunks; each step's raw physics and point cloud replayed right after it."""

    def __init__(self, substeps: int) -> None:
        self.env = gym.make(OURS, substeps=substeps)
        u = self.env.unwrapped
        self.env.reset(seed=0)
        self._rng = np.random.default_rng(0)
        cloud_rng = np.random.default_rng(0)
        self.recorder = StepRecorder(u.model, u.data, {
            "raw": lambda m, d: mujoco.mj_step(m, d, nstep=substeps),
            "fwd": mujoco.mj_fwdPosition,
            "fwd_cloud": lambda m, d: (mujoco.mj_fwdPosition(m, d), u.caster.point_cloud(d, cloud_rng))})

    def chunk(self, steps: int) -> dict[str, float]:
        """Seconds of ``steps`` env steps (``step``), their raw physics and their point clouds."""
        rec = self.recorder
        before = (rec.step_seconds, dict(rec.reference_seconds))
        low, high = self.env.action_space.low, self.env.action_space.high
        for _ in range(steps):
            _, _, terminated, truncated, _ = rec.step(self.env, self._rng.uniform(low, high).astype(np.float32))
            if terminated or truncated:
                self.env.reset()
        spent = {k: rec.reference_seconds[k] - before[1][k] for k in rec.reference_seconds}
        return {"step": rec.step_seconds - before[0], "raw": spent["raw"], "cloud": spent["fwd_cloud"] - spent["fwd"]}


def run(quick: bool = False, chunks: int | None = None, chunk_steps: int = 100) -> dict[str, Any]:
    """The peer (in its own process) and ours alternate chunks of ``chunk_steps`` steps, so
    the machine's drift (30 % or more within minutes) falls on both alike; ratios are of
    the whole run's totals."""
    chunks = chunks or (6 if quick else 30)
    result: dict[str, Any] = {"ours": OURS, "peer": PEER_ENV, "chunks": chunks, "chunk_steps": chunk_steps}
    child = None
    try:
        python = _ensure_venv()
        child = subprocess.Popen([str(python), "-c", _CHILD], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                 stderr=subprocess.PIPE, text=True)
        peer_info = json.loads(child.stdout.readline())
    except (subprocess.SubprocessError, OSError, ValueError) as err:
        detail = ""
        if child is not None:  # it started but did not answer: its stderr says why
            child.kill()
            detail = child.communicate()[1][-300:]
        result["skipped"] = f"peer environment unavailable ({type(err).__name__}: {err} {detail})".strip()
        return result
    ours = _Ours(substeps=int(peer_info["substeps"]))
    peer_chunks, our_chunks = [], []
    try:
        for _ in range(chunks):
            child.stdin.write(f"{chunk_steps}\n")
            child.stdin.flush()
            peer_chunks.append(json.loads(child.stdout.readline()))
            our_chunks.append(ours.chunk(chunk_steps))
    finally:
        child.stdin.close()
        child.wait(timeout=60)
        ours.env.close()
    u = ours.env.unwrapped
    steps = chunk_steps * chunks
    peer_total = {key: sum(c[key] for c in peer_chunks) for key in ("step", "raw")}  # seconds
    our_total = {key: sum(c[key] for c in our_chunks) for key in ("step", "raw", "cloud")}
    result["peer_figures"] = {"env_steps_per_s": steps / peer_total["step"],
                              "raw_physics_steps_per_s": steps / peer_total["raw"], **peer_info}
    result["our_figures"] = {"env_steps_per_s": steps / our_total["step"],
                             "raw_physics_steps_per_s": steps / our_total["raw"],
                             "point_cloud_ms": 1e3 * our_total["cloud"] / steps,
                             "timestep": u.model.opt.timestep, "substeps": int(peer_info["substeps"]),
                             "mujoco": mujoco.__version__, "numpy": np.__version__}
    # ratios of whole-run totals: the chunks alternate, so drift falls on both sides alike, and
    # totals do not let one chunk's harder contacts on one side stand for the run
    result["env_speed_ratio"] = peer_total["step"] / our_total["step"]
    result["env_speed_ratio_less_point_cloud"] = peer_total["step"] / (our_total["step"] - our_total["cloud"])
    result["raw_physics_ratio"] = peer_total["raw"] / our_total["raw"]
    result["env_speed_ratio_per_chunk"] = [p["step"] / o["step"] for o, p in zip(our_chunks, peer_chunks)]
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
    spread = np.percentile(r["env_speed_ratio_per_chunk"], [10, 90])
    lines.append(f"ours / peer env steps/s: {r['env_speed_ratio']:.2f}x (timestep "
                 f"{ours_f['timestep']} s, {ours_f['substeps']} substeps, random actions, "
                 f"{r['chunks']} alternating chunks of {r['chunk_steps']} steps per side, whole-run totals; "
                 f"10-90 % of the chunks' own ratios {spread[0]:.2f}-{spread[1]:.2f}); "
                 f"raw physics ours / peer {r['raw_physics_ratio']:.2f}x")
    lines.append(f"our point cloud costs {ours_f['point_cloud_ms']:.2f} ms per step (replayed right after each step); "
                 f"without it ours / peer would be {r['env_speed_ratio_less_point_cloud']:.2f}x (the peer has no "
                 f"point cloud)")
    return "\n".join(lines)
