"""Test settings: headless rendering unless the caller chose a GL backend."""

import os
import tempfile

os.environ.setdefault("MUJOCO_GL", "egl")

# Known gaps of the scripted expert, kept visible: tests that need a successful expert
# episode mark these (strictly, so the marker goes once the gap is closed). The
# hold-and-press search finds no plan that works for the Shadow hand: its fingers press the
# pump head about halfway.
EXPERT_KNOWN_GAPS = {"KITE/BottlePump-ShadowHand-v0": "no verified hold-and-press plan for the Shadow hand yet"}

# KITE checkpoints: the tests use the ones shipped in the package, never a developer's own
# (kite-train writes to $KITE_DATA_DIR/checkpoints, which is searched first).
os.environ["KITE_DATA_DIR"] = tempfile.mkdtemp(prefix="kite-test-data-")
