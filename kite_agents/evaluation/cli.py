"""``kite-eval``: evaluate agents on transfer cells, write a checked results file.

    kite-eval --agent expert --task KeyboardPress --source wuji --target allegro --episodes 10
    kite-eval --agents expert,random --grid --workers 2 --out grid.json --heatmap grid.png
    kite-eval --agent random --matrix --backend ray --address ray://head:10001 --out matrix.json
    kite-eval --agent expert --task CubePick --source gripper --target-file my_hand.urdf
    kite-eval --agent expert --task CubePick --target-file panda.urdf --root-link panda_hand --inertia-from-geometry
    kite-eval ... --resume            # continue an interrupted run (same command, same --out)
    kite-eval --merge a.json b.json --out ab.json --table ab.md   # agents run separately, one table
    kite-eval --merge cubepick.json keyboard.json bottle.json --out grid.json   # the grid a task at a time
    kite-eval --merge grid.json bottle-again.json --replace --out grid2.json  # cells re-run after a change

Names of tasks, embodiments and agents are case-insensitive; embodiments take their
short aliases (wuji, allegro, shadow). The Markdown table goes to stdout, messages and
the progress bar to stderr. Exit status: 0 done, 2 bad request, 130 interrupted (the
journal beside --out keeps every finished episode; rerun with --resume).
"""

from __future__ import annotations

import os
import sys

if sys.platform.startswith("linux"):
    os.environ.setdefault("MUJOCO_GL", "egl")  # headless rendering for --video; before MuJoCo is imported

import argparse  # noqa: E402
import datetime as _dt  # noqa: E402
import json  # noqa: E402
import shlex  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Any  # noqa: E402


def _parse_value(text: str) -> Any:
    try:
        return json.loads(text)
    except json.JSONDecodeError:
        return text


def _split_list(values: list[str] | None) -> list[str]:
    return [v.strip() for value in values or [] for v in value.split(",") if v.strip()]


def build_parser() -> argparse.ArgumentParser:
    from kite_envs import seeds
    from kite_envs.embodiments.arguments import add_robot_file_arguments

    p = argparse.ArgumentParser(prog="kite-eval", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    what = p.add_argument_group("what to evaluate")
    what.add_argument("--agent", "--agents", dest="agents", action="append", metavar="NAME[,NAME]",
                      help="agent(s), comma-separated (built-in: expert, random, kite, kite-paper, oracle, "
                           "kite-nolatent; see --list)")
    what.add_argument("--agent-opt", action="append", default=[], metavar="[AGENT:]KEY=VALUE",
                      help="an agent option (JSON value, else a string); AGENT: limits it to one agent")
    what.add_argument("--task", action="append", metavar="TASK[,TASK]", help="task(s): CubePick, KeyboardPress, "
                      "BottlePump")
    what.add_argument("--source", metavar="EMBODIMENT", help="embodiment the agent learnt from")
    what.add_argument("--target", action="append", metavar="EMB[,EMB]", help="embodiment(s) to evaluate on")
    what.add_argument("--target-file", metavar="ROBOT_FILE", help="evaluate on an imported URDF/MJCF robot")
    what.add_argument("--grid", action="store_true", help="the paper's nine transfer settings")
    what.add_argument("--matrix", action="store_true",  # with --task: that task's slice (protocol "custom")
                      help="every ordered pair of built-ins that can both do the task, x every task (with "
                           "--task: those tasks only, recorded as protocol custom)")
    what.add_argument("--env-opt", action="append", default=[], metavar="KEY=VALUE",
                      help="extra gym.make option (default: none, the benchmark's settings)")
    what.add_argument("--episodes", type=int, default=seeds.EVAL_EPISODES, help="episodes per cell (default %(default)s)")
    what.add_argument("--seed", type=int, default=None,
                      help=f"first evaluation seed (default {seeds.EVAL_SEED_START}, the canonical evaluation seeds)")
    what.add_argument("--validation", action="store_true",
                      help=f"first seed {seeds.VALIDATION_SEED_START}, the validation seeds: for choosing checkpoints "
                           "and settings without fitting the evaluation seeds (instead of --seed)")
    what.add_argument("--allow-train-seeds", action="store_true",
                      help=f"allow seeds below {seeds.TRAIN_SEED_END} (the demonstration/training range)")
    add_robot_file_arguments(p.add_argument_group("import options for --target-file"))
    how = p.add_argument_group("how to run it")
    how.add_argument("--workers", type=int, default=None,
                     help="worker processes / Ray actors (default: the cores / the cluster's CPUs; 0: in this process)")
    how.add_argument("--backend", choices=("local", "ray"), default="local", help="local process pool or Ray")
    how.add_argument("--address", help="Ray cluster to join (default: start a local Ray instance)")
    how.add_argument("--resume", action="store_true", help="continue the interrupted run journalled beside --out")
    how.add_argument("--overwrite", action="store_true", help="replace an existing --out and its journal")
    how.add_argument("--quiet", action="store_true", help="no progress bar")
    out = p.add_argument_group("output")
    out.add_argument("--out", help="results JSON (default: kite-eval-results/<UTC time>.json); the journal "
                     "goes beside it as <name>.journal.jsonl")
    out.add_argument("--table", metavar="PATH", help="also write the Markdown table there")
    out.add_argument("--merge", nargs="+", metavar="RESULTS",
                     help="instead of running: merge results files (other agents, or the same agents on other cells; "
                     "same seeds) into --out; cells that make up the grid or matrix become that protocol")
    out.add_argument("--replace", action="store_true",
                     help="with --merge: a later file's (agent, cell) replaces the same one of an earlier file "
                     "(cells re-run after a change) instead of being an error")
    out.add_argument("--table-layout", choices=["cells", "agents"], default="cells",
                     help="a row per cell (default) or a row per agent (the paper's table)")
    out.add_argument("--heatmap", metavar="PNG", help="heatmap of success, agents x cells (needs [render])")
    out.add_argument("--video", metavar="DIR", help="record the first --video-episodes episodes per cell as mp4")
    out.add_argument("--video-episodes", type=int, default=1, metavar="K", help="(default %(default)s)")
    p.add_argument("--list", action="store_true", help="list agents, tasks, embodiments and grid cells, then exit")
    return p


def _listing() -> str:
    import gymnasium as gym

    import kite_envs
    from kite_agents.evaluation.cells import GRID
    from kite_agents.interface import agent_names

    lines = [f"agents: {', '.join(agent_names())}", f"tasks: {', '.join(kite_envs.TASKS)}",
             f"embodiments: {', '.join(kite_envs.embodiments.registered())} (aliases: wuji, allegro, shadow)",
             "grid (task: source -> target):"]
    for task, source, target in GRID:
        ok = all(f"KITE/{task}-{e}-v0" in gym.registry for e in (source, target))
        lines.append(f"  {task}: {source} -> {target}{'' if ok else '  (not registered yet)'}")
    return "\n".join(lines)


def _agent_options(agents: list[str], pairs: list[str]) -> list[tuple[str, dict[str, Any]]]:
    options: dict[str, dict[str, Any]] = {a: {} for a in agents}
    lowered = {a.lower(): a for a in agents}
    for pair in pairs:
        lhs, sep, value = pair.partition("=")
        if not sep or not lhs:
            raise ValueError(f"--agent-opt {pair!r}: expected KEY=VALUE or AGENT:KEY=VALUE")
        agent, colon, key = lhs.rpartition(":")
        targets = agents if not colon else [lowered.get(agent.lower(), "")]
        if colon and not targets[0]:
            raise ValueError(f"--agent-opt {pair!r}: agent {agent!r} is not among --agents ({', '.join(agents)})")
        for a in targets:
            options[a][key] = _parse_value(value)
    return [(a, options[a]) for a in agents]


def agent_options(pairs: list[str]) -> dict[str, Any]:
    """``KEY=VALUE`` pairs (``--agent-opt`` without an agent prefix) as keyword options:
    each value a JSON value, else the string."""
    options: dict[str, Any] = {}
    for pair in pairs:
        key, sep, value = pair.partition("=")
        if not sep or not key:
            raise ValueError(f"agent option {pair!r}: expected KEY=VALUE")
        options[key] = _parse_value(value)
    return options


def _env_options(pairs: list[str]) -> dict[str, Any]:
    kwargs: dict[str, Any] = {}
    for pair in pairs:
        key, sep, value = pair.partition("=")
        if not sep or not key:
            raise ValueError(f"--env-opt {pair!r}: expected KEY=VALUE")
        if key == "render_mode":
            raise ValueError("--env-opt render_mode: use --video DIR to record episodes")
        kwargs[key] = _parse_value(value)
    return kwargs


def _first_seed(args: argparse.Namespace) -> int:
    """The run's first seed: ``--seed``, or the validation seeds' start with ``--validation``,
    else the canonical evaluation seeds' start."""
    from kite_envs import seeds

    if args.validation:
        if args.seed is not None:
            raise ValueError(f"--validation starts at the validation seeds' first seed ({seeds.VALIDATION_SEED_START});"
                             " pass --seed or --validation, not both")
        return seeds.VALIDATION_SEED_START
    return seeds.EVAL_SEED_START if args.seed is None else args.seed


def _spec(args: argparse.Namespace):
    import kite_envs
    from kite_agents.evaluation import cells as C
    from kite_agents.evaluation.harness import Evaluation
    from kite_envs.embodiments.arguments import given, robot_file_options

    agents = _split_list(args.agents)
    if not agents:
        raise ValueError("name an agent with --agent NAME (see --list)")
    chosen = [flag for flag, on in (("--grid", args.grid), ("--matrix", args.matrix)) if on]
    custom = args.task or args.target or args.target_file
    matrix_of_tasks = args.matrix and args.task and not (args.target or args.target_file or args.source)
    if len(chosen) > 1 or (chosen and (custom or args.source) and not matrix_of_tasks):
        raise ValueError("give one of --grid, --matrix (optionally with --task), or --task/--source/--target")
    if given(args) and not args.target_file:
        raise ValueError(f"{', '.join(given(args))} are import options for --target-file")
    if args.grid:
        cells, kind = C.grid_cells(), "grid"
    elif matrix_of_tasks:  # a slice of the matrix: not the matrix protocol
        cells, kind = C.matrix_cells(tuple(C.canonical_task(t) for t in _split_list(args.task))), "custom"
    elif args.matrix:
        cells, kind = C.matrix_cells(), "matrix"
    else:
        if not args.task:
            raise ValueError("say what to evaluate: --task T --source S --target E, or --grid, or --matrix")
        targets = _split_list(args.target)
        files: dict[str, str] = {}
        options: dict[str, dict[str, Any]] = {}
        if args.target_file:
            robot = kite_envs.register_embodiment(args.target_file, **robot_file_options(args))
            files[robot.name] = str(Path(args.target_file).resolve())
            options[robot.name] = robot.robot_options
            targets.append(robot.name)
        if not targets:
            raise ValueError("name a --target embodiment (or --target-file)")
        cells, kind = C.custom_cells(_split_list(args.task), args.source, targets, files, options), "custom"
    return Evaluation(agents=_agent_options(agents, args.agent_opt), cells=cells, protocol=kind,
                      episodes=args.episodes, first_seed=_first_seed(args), allow_train_seeds=args.allow_train_seeds,
                      env_kwargs=_env_options(args.env_opt))


def main(argv: list[str] | None = None) -> int:
    """Run ``kite-eval`` with ``argv`` (default ``sys.argv[1:]``); returns the exit status."""
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.list:
        print(_listing())
        return 0
    from kite_agents.evaluation import report
    from kite_agents.evaluation.harness import evaluate
    from kite_agents.evaluation.results import ResultsError
    from kite_agents.interface import MissingCheckpointError

    if args.resume and not args.out:
        parser.error("--resume needs the --out of the run to continue")
    if args.workers is not None and args.workers < 0:
        parser.error("--workers must be >= 0")
    if args.backend == "ray" and args.workers == 0:
        parser.error("--backend ray needs --workers >= 1 (or leave it out)")
    if args.address and args.backend != "ray":
        parser.error("--address is for --backend ray")
    if args.video is not None and args.video_episodes < 1:
        parser.error("--video-episodes must be >= 1")
    if args.replace and not args.merge:
        parser.error("--replace goes with --merge")
    out = Path(args.out or f"kite-eval-results/{_dt.datetime.now(_dt.timezone.utc):%Y%m%d-%H%M%S}.json")
    command = shlex.join(["kite-eval", *argv])
    try:
        if args.merge:
            from kite_agents.evaluation.results import merge_results, read_results, write_results

            if out.exists() and not args.overwrite:
                raise FileExistsError(f"{out} exists; pass --overwrite to replace it")
            doc = merge_results([read_results(p) for p in args.merge], replace=args.replace)
            write_results(doc, out)
        else:
            spec = _spec(args)
            doc = evaluate(spec, out, backend=args.backend, workers=args.workers, address=args.address,
                           resume=args.resume, overwrite=args.overwrite, video_dir=args.video,
                           video_episodes=args.video_episodes, progress=not args.quiet, command=command)
    except KeyboardInterrupt:
        journal = out.with_name(out.stem + ".journal.jsonl")
        if not journal.exists():
            print("\nkite-eval: interrupted before any episode ran", file=sys.stderr)
            return 130
        again = argv if args.out else [*argv, "--out", str(out)]
        again = again if args.resume else [*again, "--resume"]
        print(f"\nkite-eval: interrupted; every finished episode is in {journal}."
              f"\ncontinue with: {shlex.join(['kite-eval', *again])}", file=sys.stderr)
        return 130
    except (ValueError, LookupError, FileExistsError, ResultsError, MissingCheckpointError, RuntimeError) as err:
        print(f"kite-eval: error: {err}", file=sys.stderr)
        return 2
    table = report.markdown_table(doc, args.table_layout)
    print(table)
    errors = [(c["agent"], c["env_id"], e) for c in doc["cells"] for e in c["episodes"] if e["error"]]
    if errors:
        agent, env_id, first = errors[0]
        print(f"kite-eval: {len(errors)} episode(s) could not be run and count as failures; first: {agent} "
              f"{env_id} seed {first['seed']}: {first['error']}", file=sys.stderr)
    if args.merge:
        print(f"wrote {out} (merged {len(args.merge)} results files; their runs took {doc['run']['wall_s']:.1f} s)",
              file=sys.stderr)
    else:
        print(f"wrote {out} (journal {out.with_name(out.stem + '.journal.jsonl')}; {doc['run']['wall_s']:.1f} s, "
              f"{doc['run']['backend']} x {doc['run']['workers']})", file=sys.stderr)
    if args.table:
        Path(args.table).write_text(table + "\n")
        print(f"wrote {args.table}", file=sys.stderr)
    if args.heatmap:
        print(f"wrote {report.heatmap(doc, args.heatmap)}", file=sys.stderr)
    if args.video:
        print(f"videos in {args.video}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
