"""Train the intent policy pi (or ``joint_bc``) of every (task, source) the matrix needs, one after another.

The grid needs three policies (CubePick from the Gripper, KeyboardPress and BottlePump
from the WujiHand); the matrix (every ordered pair of built-ins) needs one per (task,
source): 20, of which the grid's three ship already. This runs ``kite-train policy`` for
each one still missing from ``--out``, logs its wall time, and with ``--ship`` copies the
finished ones into the package's checkpoint folder in float16 (half the size: 17 policies
at 0.38 MB keep the shipped checkpoints under the issue's 20 MB).

    python scripts/train_matrix_policies.py --out ~/.local/share/kite/matrix-policies
    python scripts/train_matrix_policies.py --out DIR --ship        # copy the finished ones in
    python scripts/train_matrix_policies.py --out DIR --replace --only CubePick:ShadowHand   # retrain a shipped one
    python scripts/train_matrix_policies.py --out DIR --ship --replace --only CubePick:ShadowHand

Each policy takes 10-20 min on one core (recording the source's demonstrations with the
scripted expert, then 3000 gradient steps), so all 17 take hours: the script resumes
where it stopped (a policy already in ``--out`` is skipped).

``--agent joint_bc`` does the same for the source-space BC baseline, with the grid's
recipe of each task (``scripts/bc_recipe.sh``: its options and steps, KeyboardPress 8000 as
on the grid, BottlePump 6000, CubePick 2000); ``--ship`` then copies them into ``baselines/checkpoints/``
through ``scripts/ship_baselines.py``:

    python scripts/train_matrix_policies.py --agent joint_bc --out DIR

``--agent retarget`` (or ``physics_retarget``) trains one checkpoint per matrix *cell*
beyond the grid's nine (105 of them), as the grid's were (``scripts/train_baselines.sh``:
the first 40 source demonstrations retargeted to the target, 1000 steps, the task's BC
options). At 0.7-0.8 MB each they stay in ``--out`` (pass ``$KITE_DATA_DIR/checkpoints``,
where ``kite-eval`` finds them), not in the package; 3-5 min each on one core:

    python scripts/train_matrix_policies.py --agent retarget --out ~/.local/share/kite/checkpoints
"""

from __future__ import annotations

import argparse
import functools
import json
import subprocess
import sys
import time
from pathlib import Path

from kite_agents import checkpoints
from kite_agents.evaluation.cells import grid_cells, matrix_cells

SHIPPED = checkpoints.SHIPPED_DIR
TASK_ORDER = ("KeyboardPress", "CubePick", "BottlePump")  # the tasks kite does best first
SCRIPTS = Path(__file__).resolve().parent


@functools.lru_cache(maxsize=None)
def retarget_settings() -> tuple[int, int]:
    """(demonstrations, gradient steps) of the retargeting baselines, read once from
    ``bc_recipe.sh`` (the grid's, as ``train_baselines.sh`` trains them)."""
    script = f'source "{SCRIPTS / "bc_recipe.sh"}"; echo "$RETARGET_DEMOS $RETARGET_STEPS"'
    demos, steps = subprocess.run(["bash", "-c", script], check=True, capture_output=True, text=True).stdout.split()
    return int(demos), int(steps)


def bc_recipe(task: str, steps: bool = True) -> list[str]:
    """The task's joint_bc options (and steps), read from ``bc_recipe.sh`` (the one copy of the recipe)."""
    script = f'source "{SCRIPTS / "bc_recipe.sh"}"; recipe {task}'
    if steps:
        script += f'; echo --steps "$(recipe_steps {task})"'
    return subprocess.run(["bash", "-c", script], check=True, capture_output=True, text=True).stdout.split()


def cell_job(agent: str, task: str, source: str, target: str, out: Path) -> tuple[Path, Path, list[str]]:
    """(shipped path, trained path, command) of one matrix cell's retarget / physics_retarget checkpoint."""
    import kite_envs
    from kite_baselines import bc

    name = bc.target_checkpoint_name(agent, task, source, kite_envs.embodiments.load(target))
    demos, steps = retarget_settings()
    cmd = ["kite-baselines", "train", agent, "--task", task, "--source", source, "--target", target,
           "--demos", str(demos), "--steps", str(steps), *bc_recipe(task, steps=False),
           "--out", str(out)]
    return bc.SHIPPED_DIR / name, out / name, cmd


def job(agent: str, task: str, source: str, demos: int, out: Path) -> tuple[Path, Path, list[str]]:
    """(shipped path, trained path, command) of one (task, source)'s checkpoint."""
    if agent == "joint_bc":
        from kite_baselines import bc, joint_bc

        name = joint_bc.checkpoint_name(task, source, demos)
        cmd = ["kite-baselines", "train", "joint_bc", "--task", task, "--source", source,
               "--demos", str(demos), *bc_recipe(task), "--out", str(out)]
        return bc.SHIPPED_DIR / name, out / name, cmd
    name = checkpoints.policy_file(task, source)
    cmd = ["kite-train", "policy", "--task", task, "--source", source, "--demos", str(demos), "--out", str(out)]
    return SHIPPED / name, out / name, cmd


def matrix_pairs() -> list[tuple[str, str]]:
    """(task, source) of every matrix cell (``kite-eval --matrix``'s), KeyboardPress first."""
    pairs = {(cell.task, cell.source) for cell in matrix_cells()}
    return sorted(pairs, key=lambda p: (TASK_ORDER.index(p[0]) if p[0] in TASK_ORDER else len(TASK_ORDER), p[1]))


def ship(out: Path, replace: list[tuple[str, ...]] | None = None) -> list[str]:
    """Copy every policy in ``out`` that the package lacks into it, in float16 (and those
    of the ``replace`` pairs over the shipped ones)."""
    import torch

    from kite_agents.policy import IntentPolicy

    shipped = []
    for task, source in matrix_pairs():
        name = checkpoints.policy_file(task, source)
        replacing = (task, source) in (replace or [])
        if ((SHIPPED / name).exists() and not replacing) or not (out / name).exists():
            continue
        groups, meta, _digest = checkpoints.load(out / name)
        policy = IntentPolicy(int(meta["num_features"]), anchored=bool(meta.get("anchored", False)))
        policy.load_state_dict(groups["policy"])
        checkpoints.save(SHIPPED, name, {"policy": policy}, meta, dtype=torch.float16)
        shipped.append(name)
    return shipped


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--agent", choices=("kite", "joint_bc", "retarget", "physics_retarget"), default="kite",
                        help="kite: the intent policy pi; joint_bc: the source-space BC baseline (one per task and "
                             "source); retarget, physics_retarget: one per matrix cell beyond the grid's")
    parser.add_argument("--out", required=True, help="folder for the trained policies (resumable)")
    parser.add_argument("--demos", type=int, default=400)
    parser.add_argument("--ship", action="store_true", help="copy the finished ones into the package, float16")
    parser.add_argument("--only", nargs="*", metavar="TASK:SOURCE[:TARGET]",
                        help="train just these pairs (retarget: cells, or every cell of a pair)")
    parser.add_argument("--replace", action="store_true",
                        help="kite: train the --only pairs even where a policy ships, and with --ship copy "
                             "them over the shipped ones (a retrain on changed labels)")
    args = parser.parse_args()
    if args.replace and (args.agent != "kite" or not args.only):
        parser.error("--replace takes --agent kite and the pairs to retrain in --only")
    replace = [tuple(p.split(":")) for p in args.only] if args.replace else []
    out = Path(args.out).expanduser()
    if args.ship and args.agent in ("retarget", "physics_retarget"):
        parser.error(f"{args.agent}'s matrix checkpoints are not shipped (105 of them): --out is where kite-eval finds them")
    if args.ship and args.agent == "joint_bc":
        return subprocess.call([sys.executable, str(SCRIPTS / "ship_baselines.py"), str(out)])
    if args.ship:
        for name in ship(out, replace):
            print(f"shipped {name}")
        return 0
    out.mkdir(parents=True, exist_ok=True)
    log = out / "times.jsonl"
    per_cell = args.agent in ("retarget", "physics_retarget")
    if per_cell:
        grid = {(c.task, c.source, c.target) for c in grid_cells()}
        wanted = [(c.task, c.source, c.target) for c in sorted(matrix_cells(), key=lambda c: (
            TASK_ORDER.index(c.task), c.source, c.target)) if (c.task, c.source, c.target) not in grid]
        if args.only:
            wanted = [w for w in wanted if any(tuple(p.split(":")) == w[:len(p.split(":"))] for p in args.only)]
    else:
        wanted = matrix_pairs()
        if args.only:
            wanted = [tuple(p.split(":")) for p in args.only]
    for key in wanted:
        task, source = key[:2]
        shipped, trained, cmd = (cell_job(args.agent, *key, out) if per_cell
                                 else job(args.agent, task, source, args.demos, out))
        if trained.exists() or (shipped.exists() and tuple(key) not in replace):
            continue
        start = time.perf_counter()
        print(" ".join(cmd), flush=True)
        rc = subprocess.call(cmd)
        seconds = time.perf_counter() - start
        with log.open("a") as f:
            f.write(json.dumps({"agent": args.agent, "task": task, "source": source,
                                "target": key[2] if per_cell else None,
                                "demos": retarget_settings()[0] if per_cell else args.demos, "rc": rc,
                                "seconds": round(seconds, 1)}) + "\n")
        print(f"{' '.join(key)}: rc {rc}, {seconds:.0f} s", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
