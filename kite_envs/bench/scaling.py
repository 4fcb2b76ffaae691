"""How the cost of one env step grows with cloud size N, camera count and embodiment DoF.

Each point: ms per ``env.step`` under random joint targets (fixed generator; best of three
identical runs), and the point cloud's share of it. Writes a PNG plot (``--plot``, needs matplotlib).
"""

from __future__ import annotations

import time
from typing import Any

import gymnasium as gym
import numpy as np

from kite_envs import embodiments


def _ms_per_step(env_id: str, steps: int, repeats: int = 3, **kwargs: Any) -> tuple[float, float]:
    """(ms per env.step, ms per point cloud), the best of ``repeats`` identical runs (the
    physics is the same every run, so the spread is the machine's)."""
    env = gym.make(env_id, **kwargs)
    u = env.unwrapped
    low, high = env.action_space.low, env.action_space.high
    actions = np.random.default_rng(0).uniform(low, high, size=(steps, len(low))).astype(np.float32)
    totals, clouds = [], []
    for _ in range(repeats):
        env.reset(seed=0)
        start = time.perf_counter()
        for a in actions:
            _, _, terminated, truncated, _ = env.step(a)
            if terminated or truncated:
                env.reset(seed=0)
        totals.append((time.perf_counter() - start) / steps * 1e3)
        cloud_rng = np.random.default_rng(1)
        start = time.perf_counter()
        for _ in range(steps):
            u.caster.point_cloud(u.data, cloud_rng)
        clouds.append((time.perf_counter() - start) / steps * 1e3)
    env.close()
    return min(totals), min(clouds)


def run(quick: bool = False, plot: str | None = "docs/images/bench_scaling.png") -> dict[str, list[dict[str, Any]]]:
    steps = 40 if quick else 150
    base = "KITE/KeyboardPress-WujiHand-v0"
    out: dict[str, list[dict[str, Any]]] = {"num_points": [], "num_cameras": [], "dof": []}
    for n in (64, 256, 512, 1024, 2048, 4096):
        total, cloud = _ms_per_step(base, steps, num_points=n)
        out["num_points"].append({"num_points": n, "ms_per_step": total, "cloud_ms": cloud})
    for c in (1, 2, 3, 4):
        total, cloud = _ms_per_step(base, steps, num_cameras=c)
        out["num_cameras"].append({"num_cameras": c, "ms_per_step": total, "cloud_ms": cloud})
    for name in embodiments.names():
        dof = embodiments.load(name).num_joints
        total, cloud = _ms_per_step(f"KITE/KeyboardPress-{name}-v0", steps)
        out["dof"].append({"embodiment": name, "dof": dof, "ms_per_step": total, "cloud_ms": cloud})
    if plot:
        _plot(out, plot)
        out["plot"] = plot  # type: ignore[assignment]
    return out


def _plot(out: dict[str, list[dict[str, Any]]], path: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(12, 3.6), sharey=True)
    for ax, key, xlabel in ((axes[0], "num_points", "points per cloud N"), (axes[1], "num_cameras", "cameras"),
                            (axes[2], "dof", "actuated joints (embodiment)")):
        rows = sorted(out[key], key=lambda r: r[key])
        x = [r[key] for r in rows]
        ax.plot(x, [r["ms_per_step"] for r in rows], "o-", label="env.step")
        ax.plot(x, [r["cloud_ms"] for r in rows], "s--", label="point cloud")
        if key == "dof":
            for r in rows:
                ax.annotate(r["embodiment"], (r["dof"], r["ms_per_step"]), fontsize=7, xytext=(3, 3),
                            textcoords="offset points")
        if key == "num_points":
            ax.set_xscale("log", base=2)
        ax.set_xlabel(xlabel)
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("ms per step")
    axes[0].legend()
    fig.suptitle("Cost of one env step (KeyboardPress, random targets, best of 3; kite-bench scaling)", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def format_table(out: dict[str, Any]) -> str:
    lines = []
    for key in ("num_points", "num_cameras", "dof"):
        cells = ", ".join(f"{r[key]}: {r['ms_per_step']:.2f} ms ({r['cloud_ms']:.2f} cloud)" for r in out[key])
        lines.append(f"{key:<12} {cells}")
    if "plot" in out:
        lines.append(f"plot: {out['plot']}")
    return "\n".join(lines)
