"""Reports of a results file: a Markdown table and a heatmap PNG (agents x cells).

Videos are recorded while the episodes run (:func:`kite_agents.evaluation.runner.run_episode`).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any


def _cells_in_order(doc: dict[str, Any]) -> list[tuple[str, str | None, str]]:
    keys: list[tuple[str, str | None, str]] = []
    for cell in doc["cells"]:
        key = (cell["task"], cell["source"], cell["target"])
        if key not in keys:
            keys.append(key)
    return keys


def _setting(key: tuple[str, str | None, str], arrow: str = "→") -> str:
    task, source, target = key
    return f"{source} {arrow} {target}" if source else target


def format_rate(summary: dict[str, Any]) -> str:
    """``97 % [92-99] 97/100`` (rate and Wilson 95 % bounds in percent; errors appended)."""
    lo, hi = summary["wilson"]
    text = (f"{100 * summary['rate']:.0f} % [{100 * lo:.0f}–{100 * hi:.0f}] "
            f"{summary['successes']}/{summary['episodes']}")
    if summary["errors"]:
        text += f" ({summary['errors']} errors)"
    return text


def markdown_table(doc: dict[str, Any], layout: str = "cells") -> str:
    """Success per cell and agent with Wilson 95 % intervals, plus a line saying the
    protocol; privileged agents are marked with an asterisk. ``layout="cells"``: a row
    per cell, a column per agent; ``"agents"``: a row per agent, a column per cell (the
    paper's table)."""
    if layout not in ("cells", "agents"):
        raise ValueError(f"layout must be 'cells' or 'agents', got {layout!r}")
    agents = [a["name"] for a in doc["agents"]]
    privileged = {a["name"] for a in doc["agents"] if a["privileged"]}
    by_key = {(c["agent"], c["task"], c["source"], c["target"]): c for c in doc["cells"]}
    marked = {a: f"{a}*" if a in privileged else a for a in agents}
    cells = _cells_in_order(doc)

    def rate(agent: str, key: tuple[str, str | None, str]) -> str:
        cell = by_key.get((agent, *key))
        return format_rate(cell["summary"]) if cell else "–"

    if layout == "cells":
        head = ["task", "source → target"] + [marked[a] for a in agents]
        rows = [[key[0], _setting(key)] + [rate(a, key) for a in agents] for key in cells]
    else:
        head = ["agent"] + [f"{key[0]} {_setting(key)}" for key in cells]
        rows = [[marked[a]] + [rate(a, key) for key in cells] for a in agents]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    lines += ["| " + " | ".join(row) + " |" for row in rows]
    p = doc["protocol"]
    note = (f"\nSuccess rate [Wilson 95 % interval] successes/episodes; {p['episodes_per_cell']} episodes per cell, "
            f"seeds {p['first_seed']}..{p['last_seed']} ({p['kind']}); suite {doc['suite_version']}")
    if doc["env_kwargs"]:
        note += f"; env options {doc['env_kwargs']} (not the benchmark's defaults)"
    if privileged:
        note += "; * privileged (reads simulator state)"
    return "\n".join(lines) + note + "."


MAX_STRIP_CELLS = 24  # more cells than this: one source x target panel per agent and task


def _pyplot() -> Any:
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        raise RuntimeError("--heatmap needs matplotlib: pip install 'kite-suite[render]'") from None
    return plt


def _save(plt: Any, fig: Any, path: str | Path) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120, bbox_inches="tight")
    plt.close(fig)
    return path


def _annotate(ax: Any, rates: Any) -> None:
    import numpy as np

    for (i, j), rate in np.ndenumerate(rates):
        if not np.isnan(rate):
            ax.text(j, i, f"{100 * rate:.0f}", ha="center", va="center", color="black" if rate > 0.6 else "white",
                    fontsize=8)


def heatmap(doc: dict[str, Any], path: str | Path, blank: str = "not a cell") -> Path:
    """Write a PNG of success rates, each square labelled with its rate in percent.

    Up to :data:`MAX_STRIP_CELLS` cells: agents (rows) x cells (columns). More (the
    matrix): one panel per agent (rows) and task (columns), sources down and targets
    across; ``blank`` says in the title what an empty square means. Needs matplotlib
    (``pip install 'kite-suite[render]'``)."""
    import numpy as np

    plt = _pyplot()
    agents = [a["name"] for a in doc["agents"]]
    keys = _cells_in_order(doc)
    by_key = {(c["agent"], c["task"], c["source"], c["target"]): c["summary"]["rate"] for c in doc["cells"]}
    episodes = doc["protocol"]["episodes_per_cell"]
    if len(keys) <= MAX_STRIP_CELLS:
        rates = np.array([[by_key.get((a, *k), np.nan) for k in keys] for a in agents])
        fig, ax = plt.subplots(figsize=(max(4.5, 2.0 + 0.7 * len(keys)), 2.6 + 0.45 * len(agents)))
        image = ax.imshow(rates, vmin=0.0, vmax=1.0, cmap="viridis", aspect="auto")
        _annotate(ax, rates)
        ax.set_xticks(range(len(keys)), [f"{k[0]}: {_setting(k, '->')}" for k in keys], rotation=60, ha="right",
                      fontsize=7)
        ax.set_yticks(range(len(agents)), agents, fontsize=9)
        ax.set_title(f"success, % ({episodes} episodes per cell)", fontsize=10)
        fig.colorbar(image, ax=ax, fraction=0.03, pad=0.02)
    else:
        tasks = list(dict.fromkeys(k[0] for k in keys))
        names = list(dict.fromkeys(n for k in keys for n in (k[1], k[2]) if n))
        size = 0.42 * len(names)
        fig, axes = plt.subplots(len(agents), len(tasks), squeeze=False,
                                 figsize=(1.6 + (size + 1.4) * len(tasks), 0.9 + (size + 1.4) * len(agents)))
        for i, agent in enumerate(agents):
            for j, task in enumerate(tasks):
                ax = axes[i][j]
                rates = np.array([[by_key.get((agent, task, s, t), np.nan) for t in names] for s in names])
                image = ax.imshow(rates, vmin=0.0, vmax=1.0, cmap="viridis")
                _annotate(ax, rates)
                ax.set_xticks(range(len(names)), names, rotation=60, ha="right", fontsize=7)
                ax.set_yticks(range(len(names)), names, fontsize=7)
                ax.set_title(f"{agent}: {task}", fontsize=9)
                ax.set_xlabel("target", fontsize=7)
                if j == 0:
                    ax.set_ylabel("source", fontsize=7)
        fig.subplots_adjust(wspace=0.35, hspace=0.45, top=1.0 - 0.7 / fig.get_figheight())
        fig.suptitle(f"success, % ({episodes} episodes per cell; blank: {blank})", fontsize=10)
        fig.colorbar(image, ax=axes, fraction=0.02, pad=0.02)
    if len(keys) <= MAX_STRIP_CELLS:
        fig.tight_layout()
    return _save(plt, fig, path)


# ----------------------------------------------------------------------------- few-shot
FewShotKey = tuple[str, str, str]  # (task, source, target) of the transfer cell


def _few_shot_n(doc: dict[str, Any]) -> int:
    """N of a few-shot run: kite's ``target_demos`` option, joint_bc's ``demos``."""
    options = doc["agents"][0]["options"]
    return int(options.get("target_demos", options.get("demos", 0)))


def few_shot_runs(docs: list[dict[str, Any]]) -> dict[FewShotKey, dict[str, dict[int, dict[str, Any]]]]:
    """Index few-shot results files (one agent, one cell each, as ``scripts/few_shot.sh``
    writes them) by transfer cell, agent and N. joint_bc runs in-domain on the target, so
    its cell is found by (task, target) among the kite runs' cells. Two runs of the same
    (cell, agent, N) are refused."""
    runs: dict[FewShotKey, dict[str, dict[int, dict[str, Any]]]] = {}
    in_domain: list[tuple[dict[str, Any], int]] = []
    for doc in docs:
        if len(doc["cells"]) != 1:
            raise ValueError(f"a few-shot results file has one cell, this one has {len(doc['cells'])}")
        cell = doc["cells"][0]
        if cell["source"] == cell["target"]:
            in_domain.append((cell, _few_shot_n(doc)))
            continue
        _file_run(runs, (cell["task"], cell["source"], cell["target"]), cell, _few_shot_n(doc))
    for cell, n in in_domain:
        keys = [k for k in runs if (k[0], k[2]) == (cell["task"], cell["target"])]
        if not keys:
            raise ValueError(f"an in-domain {cell['agent']} run on {cell['task']} {cell['target']} without the kite runs of its cell")
        for key in keys:
            _file_run(runs, key, cell, n)
    return runs


def _file_run(runs: dict, key: FewShotKey, cell: dict[str, Any], n: int) -> None:
    slot = runs.setdefault(key, {}).setdefault(cell["agent"], {})
    if n in slot:
        raise ValueError(f"two {cell['agent']} runs with N = {n} on {key[0]} {key[1]} -> {key[2]}")
    slot[n] = cell["summary"]


def _overlap(a: dict[str, Any], b: dict[str, Any]) -> bool:
    return a["wilson"][0] <= b["wilson"][1] and b["wilson"][0] <= a["wilson"][1]


def few_shot_verdict(by_n: dict[int, dict[str, Any]]) -> str:
    """How kite fine-tuned on N target demonstrations compares with kite zero-shot (N = 0):
    ``higher``/``lower`` where the Wilson 95 % intervals do not overlap, ``same`` where
    they do (a conservative test: non-overlapping intervals differ at p < 0.05)."""
    if 0 not in by_n:
        return "no zero-shot run"
    parts = []
    for n in sorted(k for k in by_n if k):
        s, zero = by_n[n], by_n[0]
        word = "same" if _overlap(s, zero) else ("higher" if s["rate"] > zero["rate"] else "lower")
        parts.append(f"{n}: {word}")
    return ", ".join(parts) or "no fine-tuned run"


def few_shot_table(docs: list[dict[str, Any]]) -> str:
    """The few-shot table: a row per transfer cell, kite with N = 0 (zero-shot) and each
    N target demonstrations, joint_bc trained in-domain on the same N, and the verdict of
    :func:`few_shot_verdict` (kite with N vs zero-shot)."""
    runs = few_shot_runs(docs)
    ns = sorted({n for agents in runs.values() for by_n in agents.values() for n in by_n})
    kite_ns = [n for n in ns if any(n in a.get("kite", {}) for a in runs.values())]
    bc_ns = [n for n in ns if n and any(n in a.get("joint_bc", {}) for a in runs.values())]
    head = (["task", "source → target"] + [f"kite N={n}" for n in kite_ns] + [f"joint_bc N={n}" for n in bc_ns]
            + ["kite with N vs zero-shot"])
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for key in sorted(runs):
        agents = runs[key]
        row = [key[0], _setting(key)]
        row += [format_rate(agents["kite"][n]) if n in agents.get("kite", {}) else "–" for n in kite_ns]
        row += [format_rate(agents["joint_bc"][n]) if n in agents.get("joint_bc", {}) else "–" for n in bc_ns]
        row.append(few_shot_verdict(agents.get("kite", {})))
        lines.append("| " + " | ".join(row) + " |")
    return "\n".join(lines)


def few_shot_plot(docs: list[dict[str, Any]], path: str | Path) -> Path:
    """A PNG panel per transfer cell: success (%) against N target demonstrations, kite
    and joint_bc, with Wilson 95 % intervals as error bars."""
    plt = _pyplot()
    runs = few_shot_runs(docs)
    keys = sorted(runs)
    cols = min(3, len(keys))
    rows = (len(keys) + cols - 1) // cols
    fig, axes = plt.subplots(rows, cols, squeeze=False, figsize=(3.4 * cols, 2.7 * rows), sharey=True)
    for ax in axes.flat[len(keys):]:
        ax.set_visible(False)
    for ax, key in zip(axes.flat, keys):
        all_ns = sorted({n for by_n in runs[key].values() for n in by_n})
        for agent, style in (("kite", "o-"), ("joint_bc", "s--")):
            by_n = runs[key].get(agent, {})
            if not by_n:
                continue
            ns = sorted(by_n)
            rates = [100 * by_n[n]["rate"] for n in ns]
            err = [[r - 100 * by_n[n]["wilson"][0] for n, r in zip(ns, rates)],
                   [100 * by_n[n]["wilson"][1] - r for n, r in zip(ns, rates)]]
            ax.errorbar([all_ns.index(n) for n in ns], rates, yerr=err, fmt=style, capsize=3, label=agent)
        ax.set_xticks(range(len(all_ns)), [str(n) for n in all_ns])
        ax.set_ylim(-5, 105)
        ax.set_title(f"{key[0]}: {_setting(key, '->')}", fontsize=8)
        ax.set_xlabel("N target demonstrations", fontsize=7)
        ax.legend(fontsize=7)
    for ax in axes[:, 0]:
        ax.set_ylabel("success, %", fontsize=8)
    episodes = sorted({s["episodes"] for a in runs.values() for by_n in a.values() for s in by_n.values()})
    fig.suptitle(f"few-shot: success vs N target demonstrations ({'/'.join(map(str, episodes))} episodes per point, "
                 "Wilson 95 %)", fontsize=9)
    fig.tight_layout()
    return _save(plt, fig, path)

