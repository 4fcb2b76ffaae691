#!/usr/bin/env bash
# The few-shot study of one transfer cell: kite zero-shot and fine-tuned on N target
# demonstrations, and joint_bc trained in-domain on the same N target demonstrations.
#   bash scripts/few_shot.sh [TASK SOURCE TARGET] [EPISODES]   # default: BottlePump WujiHand AllegroHand 20
#   N=(10 50 200) by default; FEW_SHOT_N="10 50" to change it; SKIP_JOINT_BC=1 for kite alone,
#   SKIP_KITE=1 for joint_bc alone (the table then takes the kite results already there).
# Checkpoints go to the user folder ($KITE_DATA_DIR/checkpoints); each run's results file
# to docs/bench/few-shot/<task>-<target>-<agent>-<N>.json, the table to
# docs/bench/few-shot/<task>-<target>.md (success, Wilson 95 % interval), and the table of every
# cell studied to docs/bench/few-shot/table.md (scripts/few_shot_table.py).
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
python scripts/few_shot_table.py --prefix "$pre" --out "$pre.md" --plot ""
python scripts/few_shot_table.py  # every cell studied: docs/bench/few-shot/table.md, docs/images/few_shot.png
