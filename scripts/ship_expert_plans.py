"""Plan the scripted expert for every built-in env and store the plans in the package.

    python scripts/ship_expert_plans.py

The expert caches the solutions it verified in its planning sandbox (grasps, holds) per robot
model, task and shape (:mod:`kite_envs.experts.plans`). Shipping those of the built-in robots
spares every fresh install, CI run and evaluation worker the search (seconds to a minute per
robot). Files of an older robot model or planner version are removed. Re-run after changing
a built-in robot, a task's object or a skill.
"""

from __future__ import annotations

import os
import sys
import tempfile
import time
import warnings
from pathlib import Path

import gymnasium as gym


def main() -> int:
    import kite_envs
    from kite_envs.experts import plans

    shipped = plans.SHIPPED_DIR
    work = Path(tempfile.mkdtemp(prefix="kite-plans-"))
    os.environ["KITE_CACHE_DIR"] = str(work)  # plan afresh into an empty cache ...
    plans.SHIPPED_DIR = work / "no-shipped-plans"  # ... without the shipped ones: every plan is written
    ids = [i for i in kite_envs.env_ids() if i.split("/")[1].split("-")[1] in kite_envs.embodiments.names()]
    for env_id in ids:
        tic = time.perf_counter()
        env = gym.make(env_id, num_points=16, camera_resolution=8)
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            env.reset(seed=0)
            kite_envs.make_expert(env, plan_cache=True).reset()
        note = "; ".join(str(w.message) for w in caught if issubclass(w.category, plans.PlanningWarning))
        print(f"{env_id:<36} {time.perf_counter() - tic:6.1f} s {note}", flush=True)
        env.close()
    shipped.mkdir(exist_ok=True)
    for old in shipped.glob("*.json"):
        old.unlink()
    count = 0
    for path in sorted((work / "expert-plans").glob("*.json")):
        (shipped / path.name).write_text(path.read_text())
        count += 1
    print(f"wrote {count} plans to {shipped}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
