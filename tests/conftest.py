"""Test settings: headless rendering unless the caller chose a GL backend."""

import os
import tempfile

os.environ.setdefault("MUJOCO_GL", "egl")

# Known gaps of the scripted expert, kept visible: tests that need a successful expert
# episode mark these (strictly, so the marker goes once the gap is closed). None at present
# (BottlePump-ShadowHand was one until the hold-and-press search's planner version 3).
EXPERT_KNOWN_GAPS: dict[str, str] = {}

# KITE checkpoints: the tests use the ones shipped in the package, never a developer's own
# (kite-train writes to $KITE_DATA_DIR/checkpoints, which is searched first).
os.environ["KITE_DATA_DIR"] = tempfile.mkdtemp(prefix="kite-test-data-")
