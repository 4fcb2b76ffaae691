"""File the suite's own measured grid as leaderboard submissions, one per agent, and build the site.

    python scripts/populate_leaderboard.py docs/bench/grid-table.json [more results files ...]

Replaces what is in ``leaderboard/submissions/`` (each agent is one method), then writes
``leaderboard/site/`` (index.html, heatmap, leaderboard.md).
"""

from __future__ import annotations

import json
import sys
import tempfile
from pathlib import Path

from kite_leaderboard import site
from kite_leaderboard.submission import SUBMISSIONS_DIR, file, validate

METHODS = {
    "kite": "KITE (this suite's implementation, FK-refined decoder, paced to the hand)",
    "kite-paper": "KITE (decoder output as is)",
    "kite-nolatent": "KITE without the latent (decoder on the canonical contacts; ablation)",
    "oracle": "Oracle intent (replayed source expert's contacts, target decoder)",
    "physics_retarget": "Physics-refined retargeting + BC",
    "retarget": "Kinematic retargeting + BC",
    "joint_bc": "Joint-space BC (naive joint map)",
    "expert": "Scripted expert (target robot)",
    "random": "Uniform random joint targets",
}


def main(*results: str) -> int:
    for old in SUBMISSIONS_DIR.glob("*.json"):
        old.unlink()
    with tempfile.TemporaryDirectory() as tmp:
        for path in results:
            doc = json.loads(Path(path).read_text())
            for agent in (a["name"] for a in doc["agents"]):
                meta = Path(tmp) / f"{agent}.json"
                meta.write_text(json.dumps({"method": METHODS.get(agent, agent), "authors": ["KITE suite"],
                                            "paper": None, "code": None}))
                print("filed", file(validate(Path(path), meta, agent=agent)))
    for path in site.build(Path(__file__).resolve().parents[1] / "leaderboard" / "site"):
        print("wrote", path)
    return 0


if __name__ == "__main__":
    if len(sys.argv) < 2:
        sys.exit(__doc__)
    sys.exit(main(*sys.argv[1:]))
