# The BC options of a task (kite-baselines train --help), sourced by train_baselines.sh and
# few_shot.sh (and read by train_matrix_policies.py): CubePick and BottlePump the defaults; KeyboardPress the layout direction as
# an input, the wrist relative to the flagged key, joint-input noise 0.02 and no blanking
# (the default noise of 0.1 std is 4-5 mm on the wrist, wider than a key's margin), and every point of
# the flagged key in each cloud subsample (--flagged-first, 2026-12-25: the Wuji hand in-domain 53 -> 64 of
# 100 validation episodes; only the Wuji hand's KeyboardPress checkpoint was retrained with it, the other
# sources' and the few-shot checkpoints record the recipe they were trained with, without it).
recipe() {
  case "$1" in
    KeyboardPress) echo --layout --anchor part --qpos-noise 0.02 --qpos-dropout 0 --flagged-first ;;
    *) ;;
  esac
}
# The gradient steps of the grid's shipped joint_bc checkpoint of a task (few_shot.sh keeps
# kite-baselines' default of 2000 for its N-demonstration runs).
# BottlePump 6000: on the v2 demonstrations (the hold keeps its heading) the Wuji hand's
# in-domain joint_bc went from 38 % at 2000 steps to 80 % at 6000 (validation seeds, docs/baselines.md).
recipe_steps() {
  case "$1" in
    KeyboardPress) echo 8000 ;;
    BottlePump) echo 6000 ;;
    *) echo 2000 ;;
  esac
}
# retarget and physics_retarget (train_baselines.sh's grid cells, train_matrix_policies.py's matrix
# cells): the first RETARGET_DEMOS source demonstrations retargeted, RETARGET_STEPS gradient steps.
RETARGET_DEMOS=40
RETARGET_STEPS=1000
