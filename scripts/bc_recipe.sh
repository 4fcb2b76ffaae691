# The BC options of a task (kite-baselines train --help), sourced by train_baselines.sh and
# few_shot.sh: CubePick and BottlePump the defaults; KeyboardPress the layout direction as
# an input, the wrist relative to the flagged key, joint-input noise 0.02 and no blanking
# (the default noise of 0.1 std is 4-5 mm on the wrist, wider than a key's margin).
recipe() {
  case "$1" in
    KeyboardPress) echo --layout --anchor part --qpos-noise 0.02 --qpos-dropout 0 ;;
    *) ;;
  esac
}
