"""The few-shot table of every transfer cell studied: kite zero-shot and fine-tuned on N
target demonstrations, joint_bc trained in-domain on the same N, with Wilson 95 %
intervals and, per cell, whether kite with N differs from kite zero-shot (the intervals
do not overlap). Reads the per-run results files ``scripts/few_shot.sh`` writes.

    python scripts/few_shot_table.py                       # docs/bench/few-shot/*.json
    python scripts/few_shot_table.py --prefix docs/bench/few-shot/cubepick-allegrohand --out T.md --plot ''
    python scripts/few_shot_table.py FILES... --out T.md --plot P.png
"""

from __future__ import annotations

import argparse
from pathlib import Path

from kite_agents.evaluation import report
from kite_agents.evaluation.results import read_results

FOLDER = Path("docs/bench/few-shot")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("results", nargs="*", type=Path, help=f"default: {FOLDER}/*.json")
    parser.add_argument("--prefix", help="take the files PREFIX-*.json (one cell's runs, as few_shot.sh names them)")
    parser.add_argument("--out", type=Path, default=FOLDER / "table.md", help="Markdown table (default %(default)s)")
    parser.add_argument("--plot", default="docs/images/few_shot.png",
                        help="PNG, a panel per cell (default %(default)s); '' for none")
    args = parser.parse_args()
    if args.prefix:
        prefix = Path(args.prefix)
        paths = sorted(prefix.parent.glob(f"{prefix.name}-*.json"))
        if not paths:
            parser.error(f"no results files {args.prefix}-*.json")
        shown = f" --prefix {args.prefix}"
    else:
        paths = args.results or sorted(FOLDER.glob("*.json"))
        shown = "".join(f" {p}" for p in args.results)
    docs = [read_results(p) for p in paths]
    seeds = sorted({d["protocol"]["first_seed"] for d in docs})
    episodes = sorted({c["summary"]["episodes"] for d in docs for c in d["cells"]})
    text = (f"Few-shot: kite's pi fine-tuned on N target demonstrations beside its 400 source ones (N = 0: "
            f"zero-shot, the shipped pi), joint_bc trained in-domain on the same N target demonstrations; "
            f"{'/'.join(map(str, episodes))} episodes per entry, evaluation seeds from "
            f"{'/'.join(map(str, seeds))}; success [Wilson 95 %] successes/episodes. The last column compares "
            "kite with N to kite zero-shot: higher/lower where the intervals do not overlap, same where they do. "
            "Each cell: `bash scripts/few_shot.sh TASK SOURCE TARGET EPISODES`; this table: "
            f"`python scripts/few_shot_table.py{shown}`.\n\n"
            + report.few_shot_table(docs) + "\n")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(text)
    print(text)
    if args.plot:
        print(f"plot: {report.few_shot_plot(docs, args.plot)}")


if __name__ == "__main__":
    main()
