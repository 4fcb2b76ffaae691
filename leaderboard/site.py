"""The leaderboard's static site and README table, built from the filed submissions.

``build(out)`` writes ``out/index.html`` (one table per protocol, sortable by a click on
any column head, per-cell success with Wilson 95 % intervals - for the matrix, whose 114
cells no one reads across, per task with its cells pooled -, the mean over cells; the
privileged agents - the scripted expert, the oracle - in a table of their own, not
ranked with the methods), one heatmap PNG per protocol (matplotlib, when installed) and
``out/leaderboard.md``. Every name and link from a submission is HTML-escaped; only
``http(s)`` links become anchors (the metadata check already refuses others).
"""

from __future__ import annotations

import html
from pathlib import Path
from typing import Any

from kite_agents.evaluation import report
from kite_agents.evaluation.results import wilson_interval
from kite_leaderboard.submission import PROTOCOLS, URL, Submission, load_all

SORT_SCRIPT = """
document.querySelectorAll("table.board").forEach(function (table) {
  table.querySelectorAll("th").forEach(function (th, column) {
    th.addEventListener("click", function () {
      var body = table.tBodies[0];
      var rows = Array.prototype.slice.call(body.rows);
      var descending = th.getAttribute("data-order") !== "desc";
      rows.sort(function (a, b) {
        var x = a.cells[column].getAttribute("data-key"), y = b.cells[column].getAttribute("data-key");
        var nx = parseFloat(x), ny = parseFloat(y);
        var c = (isNaN(nx) || isNaN(ny)) ? x.localeCompare(y) : nx - ny;
        return descending ? -c : c;
      });
      rows.forEach(function (row) { body.appendChild(row); });
      table.querySelectorAll("th").forEach(function (h) { h.removeAttribute("data-order"); });
      th.setAttribute("data-order", descending ? "desc" : "asc");
    });
  });
});
"""
STYLE = """
body { font-family: sans-serif; margin: 2em; color: #222; }
table.board { border-collapse: collapse; font-size: 13px; margin-bottom: 2em; }
table.board th, table.board td { border: 1px solid #ccc; padding: 4px 6px; text-align: right; }
table.board th { background: #eee; cursor: pointer; }
table.board td.text { text-align: left; }
.interval { color: #777; font-size: 11px; }
"""


def _cells(sub: Submission) -> dict[tuple, dict[str, Any]]:
    return {(c["task"], c["source"], c["target"]): c["summary"] for c in sub.results["cells"]}


def _columns(sub: Submission, kind: str) -> dict[tuple, dict[str, Any]]:
    """The table's columns for ``sub``: each grid cell, or for the matrix (114 cells, too
    many to read across) each task, its cells pooled (successes and episodes summed, the
    Wilson interval of the sums); the heatmap shows the matrix cell by cell."""
    cells = _cells(sub)
    if kind != "matrix":
        return cells
    pooled: dict[tuple, dict[str, Any]] = {}
    for (task, _source, _target), summary in cells.items():
        entry = pooled.setdefault((task, None, "all pairs"), {"successes": 0, "episodes": 0})
        entry["successes"] += summary["successes"]
        entry["episodes"] += summary["episodes"]
    for entry in pooled.values():
        entry["rate"] = entry["successes"] / max(entry["episodes"], 1)
        entry["wilson"] = list(wilson_interval(entry["successes"], entry["episodes"]))
    return pooled


def mean_rate(sub: Submission) -> float:
    rates = [s["rate"] for s in _cells(sub).values()]
    return sum(rates) / len(rates)


def _link(text: str, url: str | None) -> str:
    label = html.escape(text)
    if url and URL.match(url):
        return f'<a href="{html.escape(url, quote=True)}" rel="nofollow noopener">{label}</a>'
    return label


def _row(rank: int | str, sub: Submission, keys: list[tuple], kind: str) -> str:
    meta, agent, proto = sub.meta, sub.agent, sub.results["protocol"]
    links = " ".join(x for x in (_link("paper", meta["paper"]) if meta["paper"] else "",
                                 _link("code", meta["code"]) if meta["code"] else "") if x)
    mean = mean_rate(sub)
    cells = [f'<td class="text" data-key="{rank}">{rank}</td>',
             f'<td class="text" data-key="{html.escape(meta["method"], quote=True)}">{html.escape(meta["method"])} {links}</td>',
             f'<td class="text" data-key="{html.escape(", ".join(meta["authors"]), quote=True)}">'
             f'{html.escape(", ".join(meta["authors"]))}</td>',
             f'<td class="text" data-key="{html.escape(agent["name"], quote=True)}">{html.escape(agent["name"])}'
             f'{" (" + html.escape(agent["checkpoint"][:10]) + ")" if agent["checkpoint"] else ""}</td>',
             f'<td data-key="{proto["episodes_per_cell"]}">{proto["episodes_per_cell"]}</td>',
             f'<td data-key="{mean:.6f}"><b>{100 * mean:.1f}</b></td>']
    by_key = _columns(sub, kind)
    for key in keys:
        s = by_key[key]
        lo, hi = s["wilson"]
        cells.append(f'<td data-key="{s["rate"]:.6f}">{100 * s["rate"]:.0f}'
                     f'<br><span class="interval">[{100 * lo:.0f}-{100 * hi:.0f}]</span></td>')
    cells.append(f'<td class="text" data-key="{html.escape(sub.results["suite_version"], quote=True)}">'
                 f'{html.escape(sub.results["suite_version"])}<br>{html.escape(sub.results["created"][:10])}</td>')
    return "<tr>" + "".join(cells) + "</tr>"


def _table(subs: list[Submission], keys: list[tuple], ranked: bool, kind: str) -> str:
    head = ["#", "method", "authors", "agent (checkpoint)", "episodes / cell", "mean %"]
    head += [_column_head(k, for_html=True) for k in keys] + ["suite, date"]
    rows = [_row(i + 1 if ranked else "-", s, keys, kind) for i, s in enumerate(subs)]
    return ('<table class="board"><thead><tr>' + "".join(f"<th>{h}</th>" for h in head) + "</tr></thead><tbody>"
            + "".join(rows) + "</tbody></table>")


def _column_head(key: tuple, for_html: bool) -> str:
    """A column's head: the cell (task, source -> target), or a matrix task with its cells pooled."""
    task, source, target = key
    if source is None:
        return f"{html.escape(task)}<br>all pairs" if for_html else f"{task} (all pairs)"
    if for_html:
        return f"{html.escape(task)}<br>{html.escape(source)} &rarr; {html.escape(target)}"
    return f"{task} {source} → {target}"


def _combined(subs: list[Submission], kind: str) -> dict[str, Any]:
    """One results-like document of ``subs`` (agents named by method) for the heatmap."""
    agents, cells = [], []
    for sub in subs:
        name = sub.meta["method"] + (" *" if sub.agent["privileged"] else "")
        agents.append({"name": name, "privileged": sub.agent["privileged"]})
        cells += [dict(c, agent=name) for c in sub.results["cells"]]
    episodes = min(s.results["protocol"]["episodes_per_cell"] for s in subs)
    return {"agents": agents, "cells": cells, "protocol": {"episodes_per_cell": episodes, "kind": kind}}


def build(out: Path, submissions: list[Submission] | None = None) -> list[Path]:
    """Write the site and the Markdown table; returns the files written."""
    subs = load_all() if submissions is None else submissions
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    written: list[Path] = []
    parts = ["<!DOCTYPE html><html lang='en'><head><meta charset='utf-8'><title>KITE leaderboard</title>",
             f"<style>{STYLE}</style></head><body><h1>KITE leaderboard</h1>",
             "<p>Zero-shot cross-embodiment success on the canonical evaluation seeds, measured by "
             "<code>kite-eval</code>. Click a column head to sort. Privileged agents read simulator state; "
             "they bound the methods and are not ranked with them.</p>"]
    markdown = ["# KITE leaderboard", ""]
    for kind in PROTOCOLS:
        group = [s for s in subs if s.protocol == kind]
        if not group:
            continue
        keys = sorted({k for s in group for k in _columns(s, kind)}, key=lambda k: (k[0], k[1] or "", k[2]))
        methods = sorted((s for s in group if not s.agent["privileged"]), key=mean_rate, reverse=True)
        privileged = sorted((s for s in group if s.agent["privileged"]), key=mean_rate, reverse=True)
        parts.append(f"<h2>{html.escape(kind)}</h2>")
        if kind == "matrix":
            parts.append("<p>Every ordered pair of built-in robots that can both do the task; each task's "
                         "column pools its cells (the heatmap below shows them one by one).</p>")
        parts.append(_table(methods, keys, ranked=True, kind=kind))
        if privileged:
            parts.append("<h3>privileged (not ranked)</h3>" + _table(privileged, keys, ranked=False, kind=kind))
        try:
            png = report.heatmap(_combined(methods + privileged, kind), out / f"heatmap-{kind}.png")
            written.append(png)
            parts.append(f'<p><img src="{png.name}" alt="success per cell, {kind}"></p>')
        except ImportError:
            parts.append("<p>(no heatmap: matplotlib is not installed)</p>")
        markdown += [f"## {kind}", "", "| # | method | agent | episodes / cell | mean % | "
                     + " | ".join(_column_head(k, for_html=False) for k in keys) + " |",
                     "|" + "---|" * (5 + len(keys))]
        for rank, sub in [(str(i + 1), s) for i, s in enumerate(methods)] + [("*", s) for s in privileged]:
            by_key = _columns(sub, kind)
            method = sub.meta["method"].replace("|", "\\|")
            markdown.append(f"| {rank} | {method} | {sub.agent['name']} | {sub.results['protocol']['episodes_per_cell']} "
                            f"| {100 * mean_rate(sub):.1f} | "
                            + " | ".join(f"{100 * by_key[k]['rate']:.0f}" for k in keys) + " |")
        markdown += ["", "\\* privileged (reads simulator state), not ranked." if privileged else "", ""]
    parts.append(f"<script>{SORT_SCRIPT}</script></body></html>")
    index = out / "index.html"
    index.write_text("\n".join(parts))
    table = out / "leaderboard.md"
    table.write_text("\n".join(markdown).rstrip() + "\n")
    return [index, table, *written]
