#!/usr/bin/env bash
# Train every shipped baseline checkpoint of the grid (docs/baselines.md lists the figures).
#   bash scripts/train_baselines.sh [OUT]      # OUT: checkpoint folder (default: the user folder)
# joint_bc: 400 source demonstrations per grid source; retarget and physics_retarget: the
# first DEMOS (default 40) source demonstrations retargeted to each grid target, STEPS
# (default 1000) gradient steps. BC recipe per task (kite-baselines train --help):
# CubePick and BottlePump the defaults; KeyboardPress the layout direction as an input,
# the wrist relative to the flagged key, joint-input noise 0.02 and no blanking (the
# default noise of 0.1 std is 4-5 mm on the wrist, wider than a key's margin). The
# KeyboardPress recipe did not help BottlePump (joint_bc in-domain 0/30 at 6000 steps, no
# hold in 10 episodes, docs/baselines.md), so BottlePump keeps the default options, with
# 6000 steps (recipe_steps).
set -euo pipefail
OUT=${1:-}
source "$(dirname "$0")/bc_recipe.sh"  # recipe TASK, recipe_steps TASK, RETARGET_DEMOS, RETARGET_STEPS
DEMOS=${DEMOS:-$RETARGET_DEMOS}
STEPS=${STEPS:-$RETARGET_STEPS}
out_args=()
[[ -n "$OUT" ]] && out_args=(--out "$OUT")
kite-baselines train joint_bc --task CubePick --source Gripper --demos 400 "${out_args[@]}"
kite-baselines train joint_bc --task KeyboardPress --source WujiHand --demos 400 --steps "$(recipe_steps KeyboardPress)" $(recipe KeyboardPress) "${out_args[@]}"
kite-baselines train joint_bc --task BottlePump --source WujiHand --demos 400 --steps "$(recipe_steps BottlePump)" "${out_args[@]}"
for cell in "CubePick Gripper BarrettHand" "CubePick Gripper AllegroHand" "CubePick Gripper WujiHand" \
            "KeyboardPress WujiHand BarrettHand" "KeyboardPress WujiHand AllegroHand" "KeyboardPress WujiHand Composite" \
            "BottlePump WujiHand BarrettHand" "BottlePump WujiHand AllegroHand" "BottlePump WujiHand Composite"; do
  set -- $cell
  for baseline in retarget physics_retarget; do
    kite-baselines train "$baseline" --task "$1" --source "$2" --target "$3" --demos "$DEMOS" --steps "$STEPS" \
      $(recipe "$1") "${out_args[@]}"
  done
done
