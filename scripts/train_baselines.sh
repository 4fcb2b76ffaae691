#!/usr/bin/env bash
# Train every shipped baseline checkpoint of the grid (docs/baselines.md lists the figures).
#   bash scripts/train_baselines.sh [OUT]      # OUT: checkpoint folder (default: the user folder)
# joint_bc: 400 source demonstrations per grid source; retarget and physics_retarget: the
# first DEMOS (default 100) source demonstrations retargeted to each grid target.
set -euo pipefail
OUT=${1:-}
DEMOS=${DEMOS:-100}
out_args=()
[[ -n "$OUT" ]] && out_args=(--out "$OUT")
for cell in "CubePick Gripper" "KeyboardPress WujiHand" "BottlePump WujiHand"; do
  set -- $cell
  kite-baselines train joint_bc --task "$1" --source "$2" --demos 400 "${out_args[@]}"
done
for cell in "CubePick Gripper BarrettHand" "CubePick Gripper AllegroHand" "CubePick Gripper WujiHand" \
            "KeyboardPress WujiHand BarrettHand" "KeyboardPress WujiHand AllegroHand" "KeyboardPress WujiHand Composite" \
            "BottlePump WujiHand BarrettHand" "BottlePump WujiHand AllegroHand" "BottlePump WujiHand Composite"; do
  set -- $cell
  for baseline in retarget physics_retarget; do
    kite-baselines train "$baseline" --task "$1" --source "$2" --target "$3" --demos "$DEMOS" "${out_args[@]}"
  done
done
