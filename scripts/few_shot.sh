#!/usr/bin/env bash
# The few-shot study of one transfer cell: kite zero-shot and fine-tuned on N target
# demonstrations, and joint_bc trained in-domain on the same N target demonstrations.
#   bash scripts/few_shot.sh [TASK SOURCE TARGET] [EPISODES]   # default: BottlePump WujiHand AllegroHand 20
#   N=(10 50 200) by default; FEW_SHOT_N="10 50" to change it; SKIP_JOINT_BC=1 for kite alone,
#   SKIP_KITE=1 for joint_bc alone (the table then takes the kite results already there).
# Checkpoints go to the user folder ($KITE_DATA_DIR/checkpoints); each run's results file
# to docs/bench/few-shot/<task>-<target>-<agent>-<N>.json, the table to
# docs/bench/few-shot/<task>-<target>.md (success, Wilson 95 % interval).
set -euo pipefail
source "$(dirname "$0")/bc_recipe.sh"  # recipe TASK: joint_bc's options for the task, as the shipped checkpoints'
TASK=${1:-BottlePump}; SOURCE=${2:-WujiHand}; TARGET=${3:-AllegroHand}; EPISODES=${4:-20}
NS=(${FEW_SHOT_N:-10 50 200})
WORK=docs/bench/few-shot
mkdir -p "$WORK"
pre="$WORK/${TASK,,}-${TARGET,,}"
workers=(); [[ -n "${WORKERS:-}" ]] && workers=(--workers "$WORKERS")  # default: kite-eval's (the cores)
cell=(--task "$TASK" --source "$SOURCE" --target "$TARGET" --episodes "$EPISODES" --quiet "${workers[@]}")
if [[ -z "${SKIP_KITE:-}" ]]; then kite-eval --agent kite "${cell[@]}" --out "$pre-kite-0.json" --overwrite >/dev/null; fi
for n in "${NS[@]}"; do
  if [[ -z "${SKIP_KITE:-}" ]]; then
    kite-train policy --task "$TASK" --source "$SOURCE" --target "$TARGET" --target-demos "$n"
    kite-eval --agent kite --agent-opt "target_demos=$n" "${cell[@]}" --out "$pre-kite-$n.json" --overwrite >/dev/null
  fi
  if [[ -z "${SKIP_JOINT_BC:-}" ]]; then
    kite-baselines train joint_bc --task "$TASK" --source "$TARGET" --demos "$n" $(recipe "$TASK")
    kite-eval --agent joint_bc --agent-opt "demos=$n" --task "$TASK" --source "$TARGET" --target "$TARGET" \
      --episodes "$EPISODES" --quiet "${workers[@]}" --out "$pre-joint_bc-$n.json" --overwrite >/dev/null
  fi
done
rm -f "$pre"-*.journal.jsonl
parts=("$pre"-*.json)
python - "$pre.md" "${parts[@]}" <<'PY'
import json, sys
from kite_agents.evaluation.results import read_results
rows = {}
for path in sys.argv[2:]:
    doc = read_results(path)
    options = doc["agents"][0]["options"]
    n = int(options.get("target_demos", options.get("demos", 0)))
    cell = doc["cells"][0]
    s = cell["summary"]
    rows.setdefault(n, {})[cell["agent"]] = f"{100 * s['rate']:.0f} % [{100 * s['wilson'][0]:.0f}-{100 * s['wilson'][1]:.0f}] {s['successes']}/{s['episodes']}"
cell = doc["cells"][0]
kite_runs = [p for p in sys.argv[2:] if read_results(p)["cells"][0]["agent"] == "kite"] or sys.argv[2:]
first = read_results(kite_runs[0])
kite0 = first["cells"][0]
head = (f"Few-shot, {kite0['task']} {kite0['source']} -> {kite0['target']}, {kite0['summary']['episodes']} episodes per entry "
        f"(evaluation seeds from {first['protocol']['first_seed']}). kite: pi of {kite0['source']} "
        "fine-tuned on N target demonstrations beside its 400 source ones (N = 0: zero-shot, the shipped pi); joint_bc: "
        f"trained in-domain on the same N target demonstrations (the task's BC recipe). `bash scripts/few_shot.sh {kite0['task']} {kite0['source']} {kite0['target']} "
        f"{kite0['summary']['episodes']}`")
lines = [head, "",
         "| N target demos | kite | joint_bc (in-domain) |", "|---|---|---|"]
for n in sorted(rows):
    lines.append(f"| {n} | {rows[n].get('kite', '-')} | {rows[n].get('joint_bc', '-')} |")
open(sys.argv[1], "w").write("\n".join(lines) + "\n")
print("\n".join(lines))
PY
