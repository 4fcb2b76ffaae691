"""Train the intent policy pi (or ``joint_bc``) of every (task, source) the matrix needs, one after another.

The grid needs three policies (CubePick from the Gripper, KeyboardPress and BottlePump
from the WujiHand); the matrix (every ordered pair of built-ins) needs one per (task,
source): 20, of which the grid's three ship already. This runs ``kite-train policy`` for
each one still missing from ``--out``, logs its wall time, and with ``--ship`` copies the
finished ones into the package's checkpoint folder in float16 (half the size: 17 policies
at 0.38 MB keep the shipped checkpoints under the issue's 20 MB).

    python scripts/train_matrix_policies.py --out ~/.local/share/kite/matrix-policies
    python scripts/train_matrix_policies.py --out DIR --ship        # copy the finished ones in

Each policy takes 10-20 min on one core (recording the source's demonstrations with the
scripted expert, then 3000 gradient steps), so all 17 take hours: the script resumes
where it stopped (a policy already in ``--out`` is skipped).

``--agent joint_bc`` does the same for the source-space BC baseline, with the grid's
recipe of each task (``scripts/bc_recipe.sh``: its options and steps, KeyboardPress 8000 as
on the grid, the other tasks 2000); ``--ship`` then copies them into ``baselines/checkpoints/``
through ``scripts/ship_baselines.py``:

    python scripts/train_matrix_policies.py --agent joint_bc --out DIR
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

from kite_agents import checkpoints
from kite_agents.evaluation.cells import matrix_cells

SHIPPED = checkpoints.SHIPPED_DIR
TASK_ORDER = ("KeyboardPress", "CubePick", "BottlePump")  # the tasks kite does best first
SCRIPTS = Path(__file__).resolve().parent


def bc_recipe(task: str) -> list[str]:
    """The task's joint_bc options and steps, read from ``bc_recipe.sh`` (the one copy of the recipe)."""
    script = f'source "{SCRIPTS / "bc_recipe.sh"}"; recipe {task}; echo --steps "$(recipe_steps {task})"'
    return subprocess.run(["bash", "-c", script], check=True, capture_output=True, text=True).stdout.split()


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


def ship(out: Path) -> list[str]:
    """Copy every policy in ``out`` that the package lacks into it, in float16."""
    import torch

    from kite_agents.policy import IntentPolicy

    shipped = []
    for task, source in matrix_pairs():
        name = checkpoints.policy_file(task, source)
        if (SHIPPED / name).exists() or not (out / name).exists():
            continue
        groups, meta, _digest = checkpoints.load(out / name)
        policy = IntentPolicy(int(meta["num_features"]), anchored=bool(meta.get("anchored", False)))
        policy.load_state_dict(groups["policy"])
        checkpoints.save(SHIPPED, name, {"policy": policy}, meta, dtype=torch.float16)
        shipped.append(name)
    return shipped


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--agent", choices=("kite", "joint_bc"), default="kite",
                        help="kite: the intent policy pi; joint_bc: the source-space BC baseline")
    parser.add_argument("--out", required=True, help="folder for the trained policies (resumable)")
    parser.add_argument("--demos", type=int, default=400)
    parser.add_argument("--ship", action="store_true", help="copy the finished ones into the package, float16")
    parser.add_argument("--only", nargs="*", metavar="TASK:SOURCE", help="train just these pairs")
    args = parser.parse_args()
    out = Path(args.out).expanduser()
    if args.ship and args.agent == "joint_bc":
        return subprocess.call([sys.executable, str(SCRIPTS / "ship_baselines.py"), str(out)])
    if args.ship:
        for name in ship(out):
            print(f"shipped {name}")
        return 0
    out.mkdir(parents=True, exist_ok=True)
    log = out / "times.jsonl"
    wanted = matrix_pairs()
    if args.only:
        wanted = [tuple(p.split(":")) for p in args.only]
    for task, source in wanted:
        shipped, trained, cmd = job(args.agent, task, source, args.demos, out)
        if shipped.exists() or trained.exists():
            continue
        start = time.perf_counter()
        print(" ".join(cmd), flush=True)
        rc = subprocess.call(cmd)
        seconds = time.perf_counter() - start
        with log.open("a") as f:
            f.write(json.dumps({"agent": args.agent, "task": task, "source": source, "demos": args.demos, "rc": rc,
                                "seconds": round(seconds, 1)}) + "\n")
        print(f"{task} {source}: rc {rc}, {seconds:.0f} s", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
