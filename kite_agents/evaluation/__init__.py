"""The evaluation harness behind ``kite-eval``.

- :mod:`~kite_agents.evaluation.cells`: the grid, the matrix, custom cells;
- :mod:`~kite_agents.evaluation.harness`: :class:`Evaluation` and :func:`evaluate` (one run);
- :mod:`~kite_agents.evaluation.runner`: episodes and backends (inline, process pool, Ray);
- :mod:`~kite_agents.evaluation.results`: the results schema, journal, Wilson intervals;
- :mod:`~kite_agents.evaluation.report`: Markdown table, heatmap;
- :mod:`~kite_agents.evaluation.cli`: the ``kite-eval`` command.

Names below are imported on first use, so importing this package loads no simulator
(``kite-eval`` sets ``MUJOCO_GL`` before MuJoCo is imported).
"""

from __future__ import annotations

import importlib
from typing import Any

_EXPORTS = {
    "Cell": "cells", "GRID": "cells", "grid_cells": "cells", "matrix_cells": "cells", "custom_cells": "cells",
    "Evaluation": "harness", "evaluate": "harness", "preflight": "harness",
    "read_results": "results", "write_results": "results", "check_results": "results", "wilson_interval": "results",
    "ResultsError": "results", "outcomes": "results", "merge_results": "results",
    "markdown_table": "report", "heatmap": "report",
}
__all__ = sorted(_EXPORTS)


def __getattr__(name: str) -> Any:
    if name not in _EXPORTS:
        raise AttributeError(f"module 'kite_agents.evaluation' has no attribute {name!r}")
    return getattr(importlib.import_module(f"kite_agents.evaluation.{_EXPORTS[name]}"), name)
