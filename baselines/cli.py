"""``kite-baselines``: train the baseline zoo's checkpoints.

    kite-baselines train joint_bc --task CubePick --source Gripper
    kite-baselines train retarget --task CubePick --source Gripper --target AllegroHand
    kite-baselines train physics_retarget --task CubePick --source Gripper --target AllegroHand --demos 100

Checkpoints go to ``--out`` (default the user folder, ``$KITE_DATA_DIR/checkpoints``),
where ``kite-eval --agent joint_bc`` (or ``retarget``) finds them before the shipped ones
in ``baselines/checkpoints/``. Each run prints its wall time and held-out figures and
writes a JSON report beside the checkpoint. Source demonstrations are the Minari datasets
of ``kite-demos`` (recorded on the spot if missing).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import kite_envs
from kite_agents import checkpoints

MAX_SOURCE_DEMOS = 800  # the paper's budget per task, as for kite-train


def _task(name: str) -> str:
    task = {t.lower(): t for t in kite_envs.TASKS}.get(name.lower())
    if task is None:
        raise SystemExit(f"kite-baselines: unknown task {name!r}; valid: {', '.join(kite_envs.TASKS)}")
    return task


def train_command(args: argparse.Namespace) -> int:
    from kite_baselines import bc

    if not 1 <= args.demos <= MAX_SOURCE_DEMOS:
        raise SystemExit(f"kite-baselines: --demos must be 1..{MAX_SOURCE_DEMOS}, got {args.demos}")
    task, source = _task(args.task), kite_envs.embodiments.load(args.source).name
    recipe = {"layout": args.layout, "anchor": args.anchor, "qpos_noise": args.qpos_noise,
              "qpos_dropout": args.qpos_dropout, "flagged_first": args.flagged_first}
    if not 0 <= args.qpos_dropout <= 1 or args.qpos_noise < 0:
        raise SystemExit("kite-baselines: --qpos-noise must be >= 0 and --qpos-dropout within 0..1")
    if not args.action_noise >= 0:
        raise SystemExit(f"kite-baselines: --action-noise must be >= 0 (m), got {args.action_noise}")
    if args.action_noise and args.baseline != "joint_bc":
        raise SystemExit(f"kite-baselines: --action-noise applies to joint_bc's source demonstrations, not to {args.baseline}")
    meta = {"suite_version": kite_envs.__version__, "task": task, "source": source, "demos": args.demos,
            "steps": args.steps, "seed": args.seed, "recipe": recipe}
    if args.baseline == "joint_bc":
        from kite_baselines import joint_bc

        if args.action_noise:
            recipe["action_noise"] = args.action_noise  # recorded in the checkpoint's recipe
        result = joint_bc.train(task, source, demos=args.demos, steps=args.steps, seed=args.seed, **recipe)
        name = joint_bc.checkpoint_name(task, source, args.demos)
    else:
        if not args.target:
            raise SystemExit(f"kite-baselines: {args.baseline} needs --target (the robot the demonstrations are retargeted to)")
        import importlib

        module = importlib.import_module(f"kite_baselines.{args.baseline}")
        target = kite_envs.embodiments.load(args.target)
        result, retargeting = module.train(task, source, target.name, demos=args.demos, steps=args.steps,
                                           seed=args.seed, **recipe)
        name = module.checkpoint_name(task, source, target)
        meta.update(target=target.name, retargeting=retargeting)
    meta.update(episodes=result.episodes, frames=result.frames, seconds=round(result.seconds, 1),
                validation=result.validation)
    out = Path(args.out) if args.out else checkpoints.user_dir()
    path = bc.save(result.policy, out, name, meta)
    report = path.with_suffix(".json")
    report.write_text(json.dumps({"meta": meta, "history": result.history}, indent=1))
    print(f"trained {args.baseline} for {task} from {source} ({result.episodes} episodes, {result.frames} frames) "
          f"in {result.seconds:.0f} s; held out: {json.dumps(result.validation)}")
    print(f"wrote {path} and {report}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="kite-baselines", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="command", required=True, metavar="{train}")
    tr = sub.add_parser("train", help="train one baseline checkpoint")
    tr.add_argument("baseline", choices=["joint_bc", "retarget", "physics_retarget"])
    tr.add_argument("--task", required=True)
    tr.add_argument("--source", required=True, help="the robot whose demonstrations are used")
    tr.add_argument("--target", help="retarget, physics_retarget: the robot the demonstrations are retargeted to")
    tr.add_argument("--demos", type=int, default=400, help=f"source episodes (at most {MAX_SOURCE_DEMOS})")
    tr.add_argument("--steps", type=int, default=2000, help="gradient steps")
    tr.add_argument("--seed", type=int, default=0)
    tr.add_argument("--out", help="checkpoint folder (default: the user folder)")
    from kite_baselines import bc

    recipe = tr.add_argument_group("BC recipe (kite_baselines.bc.train; the defaults are the CubePick recipe)")
    recipe.add_argument("--qpos-noise", type=float, default=bc.QPOS_NOISE,
                        help="std of the noise on the standardised joint input (default %(default)s)")
    recipe.add_argument("--qpos-dropout", type=float, default=bc.QPOS_DROPOUT,
                        help="share of samples whose joint input is blanked (default %(default)s)")
    recipe.add_argument("--layout", action="store_true", help="add the cloud's layout direction to the input")
    recipe.add_argument("--anchor", choices=("cloud", "part"), default="cloud",
                        help="wrist x, y relative to the cloud's centre or to the flagged part (default %(default)s)")
    recipe.add_argument("--flagged-first", action="store_true",
                        help="every point of the flagged part (the next key, the pump head) in each cloud "
                             "subsample, the rest at random (default: all at random)")
    recipe.add_argument("--action-noise", type=float, default=0.0, metavar="M",
                        help="joint_bc: train on demonstrations recorded with this much noise (m) injected into the "
                             "executed wrist targets, the expert's targets as labels (DART; kite_envs.demos.ActionNoise); "
                             "default 0, the plain demonstrations")
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return train_command(args)
    except (ValueError, LookupError, ImportError) as err:
        print(f"kite-baselines: {err}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
