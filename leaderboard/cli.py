"""``kite-leaderboard``: file, verify and publish leaderboard submissions.

    kite-leaderboard submit results.json --meta meta.json [--agent NAME]
    kite-leaderboard verify <id> --episodes 5
    kite-leaderboard build --out site/
    kite-leaderboard list

``submit`` validates a ``kite-eval --grid`` (or ``--matrix``) results file of one agent
(``--agent`` picks one from a run of several) and the submitter's metadata
(``{"method": ..., "authors": [...], "paper": URL or null, "code": URL or null}``) and
files it under ``leaderboard/submissions/`` (``--dir`` for another folder); a refused
submission exits 2 with the reason. ``verify`` re-runs K randomly chosen episodes (seeded
by ``--seed``) with the named agent, when it is installed, and reports whether their
outcomes match the submitted ones (exit 1 if any differs). ``build`` writes the static
site (``index.html``, heatmaps) and ``leaderboard.md``.
"""

from __future__ import annotations

import argparse
import json
import random
import sys
from pathlib import Path

from kite_leaderboard import site
from kite_leaderboard.submission import SUBMISSIONS_DIR, SubmissionError, file, load_all, validate


def verify(submission_id: str, episodes: int, seed: int = 0, folder: Path = SUBMISSIONS_DIR) -> tuple[int, list[str]]:
    """Re-run ``episodes`` random episodes of a filed submission: (matches, report lines)."""
    from kite_agents.evaluation.runner import Episode, Job, run_episode
    from kite_agents.interface import agent_names

    found = [s for s in load_all(folder) if s.id == submission_id]
    if not found:
        raise SubmissionError(f"no submission {submission_id!r} in {folder} "
                              f"(filed: {', '.join(s.id for s in load_all(folder)) or 'none'})")
    sub = found[0]
    agent = sub.agent
    if agent["name"].lower() not in agent_names():
        raise SubmissionError(f"agent {agent['name']!r} is not installed here, so {submission_id} cannot be re-run "
                              f"(installed: {', '.join(agent_names())})")
    pool = [(cell, e) for cell in sub.results["cells"] for e in cell["episodes"]]
    picks = random.Random(seed).sample(pool, min(episodes, len(pool)))
    options = json.dumps(agent["options"], sort_keys=True)
    matches, lines = 0, []
    for cell, claimed in picks:
        job = Job(agent["name"], options, cell["task"], cell["source"], cell["target"], None, "{}")
        got = run_episode(Episode(job, claimed["seed"]))
        same = (got["success"], got["length"]) == (claimed["success"], claimed["length"]) and got["error"] is None
        matches += same
        lines.append(f"{'match' if same else 'DIFFERS'}: {cell['task']} {cell['source']} -> {cell['target']} "
                     f"seed {claimed['seed']}: submitted success={claimed['success']} length={claimed['length']}, "
                     f"re-run success={got['success']} length={got['length']}"
                     + (f" error={got['error']}" if got["error"] else ""))
    return matches, lines


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="kite-leaderboard", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--dir", default=str(SUBMISSIONS_DIR), help="the submissions folder")
    sub = parser.add_subparsers(dest="command", required=True, metavar="{submit,verify,build,list}")
    s = sub.add_parser("submit", help="validate and file a submission")
    s.add_argument("results")
    s.add_argument("--meta", required=True)
    s.add_argument("--agent", help="the agent to submit from a results file of several")
    s.add_argument("--check", action="store_true", help="validate only, file nothing")
    v = sub.add_parser("verify", help="re-run random episodes of a submission")
    v.add_argument("id")
    v.add_argument("--episodes", type=int, default=5)
    v.add_argument("--seed", type=int, default=0)
    b = sub.add_parser("build", help="write the static site and the Markdown table")
    b.add_argument("--out", default="leaderboard-site")
    sub.add_parser("list", help="list the filed submissions")
    args = parser.parse_args(argv)
    folder = Path(args.dir)
    try:
        if args.command == "submit":
            submission = validate(Path(args.results), Path(args.meta), args.agent, load_all(folder))
            if args.check:
                print(f"valid: would be filed as {submission.id}")
            else:
                print(f"filed {submission.id}: {file(submission, folder)}")
        elif args.command == "verify":
            matches, lines = verify(args.id, args.episodes, args.seed, folder)
            print("\n".join(lines))
            print(f"{matches}/{len(lines)} re-run episodes match the submission")
            return 0 if matches == len(lines) else 1
        elif args.command == "build":
            for path in site.build(Path(args.out), load_all(folder)):
                print(f"wrote {path}")
        else:
            for s_ in load_all(folder):
                print(f"{s_.id}\t{s_.protocol}\t{s_.agent['name']}\t{100 * site.mean_rate(s_):.1f} %")
    except SubmissionError as err:
        print(f"kite-leaderboard: refused: {err}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
