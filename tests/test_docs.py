"""The tutorial's Python blocks run, in order, as a reader would run them."""

from __future__ import annotations

import contextlib
import io
import re
from pathlib import Path

TUTORIAL = Path(__file__).resolve().parents[1] / "docs" / "tutorial.md"


def test_tutorial_blocks_run():
    blocks = re.findall(r"```python\n(.*?)```", TUTORIAL.read_text(), flags=re.S)
    assert len(blocks) == 3
    namespace: dict = {}
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        for block in blocks:
            exec(compile(block, str(TUTORIAL), "exec"), namespace)  # noqa: S102 - our own docs
    printed = out.getvalue()
    assert "(512, 3) (512, 2) (26,)" in printed
    assert "success: True" in printed
    assert "2 episodes" in printed
    assert "9 actuated joints, 258 template points" in printed
    assert "the imported hand pressed the key: True" in printed
