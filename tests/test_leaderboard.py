"""Leaderboard submissions are hostile input: each bad one is refused with its reason; the site escapes."""

from __future__ import annotations

import copy
import json
from pathlib import Path

import pytest

from kite_agents.evaluation import results as R
from kite_agents.evaluation.cells import grid_cells, matrix_cells
from kite_leaderboard import site, submission
from kite_leaderboard.cli import main as cli
from kite_leaderboard.submission import SubmissionError, file, load_all, validate

EPISODES = 10
SHA = "ab" * 32
META = {"method": "My method", "authors": ["A. Author", "B. Author"], "paper": "https://example.org/paper",
        "code": "https://github.com/example/method"}


def grid_doc(agent: str = "my_agent", wins: int | dict[str, int] = 3, privileged: bool = False,
             checkpoint: str | None = SHA, kind: str = "grid") -> dict:
    """A valid kite-eval results document of one agent on the grid (or ``kind="matrix"``):
    ``wins`` successes per cell (or per task: {task: wins})."""
    cells = []
    for cell in grid_cells() if kind == "grid" else matrix_cells():
        won = wins[cell.task] if isinstance(wins, dict) else wins
        episodes = [{"seed": 10_000_000 + i, "success": i < won, "return": float(i < won), "length": 50 + i,
                     "failure": None if i < won else "time limit", "agent_ms_per_step": 1.0, "error": None}
                    for i in range(EPISODES)]
        cells.append({"agent": agent, **cell.describe(), "checkpoint": checkpoint,
                      "summary": R.summarize(episodes), "episodes": episodes})
    doc = {"schema_version": 1, "suite_version": "0.2.0", "command": f"kite-eval --{kind}", "created": "2026-12-18T10:00:00Z",
           "protocol": {"kind": kind, "episodes_per_cell": EPISODES, "first_seed": 10_000_000,
                        "last_seed": 10_000_000 + EPISODES - 1, "train_seeds_allowed": False},
           "env_kwargs": {}, "run": {"backend": "local", "workers": 2, "wall_s": 1.0},
           "agents": [{"name": agent, "version": "1", "checkpoint": checkpoint, "privileged": privileged, "options": {}}],
           "cells": cells}
    R.check_results(doc)
    return doc


def _write(tmp_path: Path, doc, meta, name: str = "r") -> tuple[Path, Path]:
    results_path, meta_path = tmp_path / f"{name}.json", tmp_path / f"{name}-meta.json"
    results_path.write_text(doc if isinstance(doc, str) else json.dumps(doc))
    meta_path.write_text(meta if isinstance(meta, str) else json.dumps(meta))
    return results_path, meta_path


def _resummarize(doc: dict) -> dict:
    for cell in doc["cells"]:
        cell["summary"] = R.summarize(cell["episodes"])
    return doc


def _meta(**changes) -> dict:
    return {**META, **changes}


def _doc(change) -> dict:
    doc = grid_doc()
    change(doc)
    return doc


def _drop_cell(doc):
    doc["cells"].pop()


def _swap_cell(doc):
    doc["cells"][0].update(task="CubePick", source="Gripper", target="ShadowHand", env_id="KITE/CubePick-ShadowHand-v0")


def _two_agents(doc):
    other = copy.deepcopy(doc["cells"])
    for c in other:
        c["agent"] = "other"
    doc["cells"] += other
    doc["agents"].append(dict(doc["agents"][0], name="other"))


def _inflate(doc):
    doc["cells"][0]["summary"]["successes"] += 1


def _duplicate_seed(doc):
    doc["cells"][0]["episodes"][1]["seed"] = doc["cells"][0]["episodes"][0]["seed"]


def _custom(doc):
    doc["protocol"]["kind"] = "custom"


def _shift_seeds(doc):
    doc["protocol"].update(first_seed=10_000_050, last_seed=10_000_059)
    for c in doc["cells"]:
        for i, e in enumerate(c["episodes"]):
            e["seed"] = 10_000_050 + i


def _few_episodes(doc):
    doc["protocol"].update(episodes_per_cell=5, last_seed=10_000_004)
    for c in doc["cells"]:
        c["episodes"] = c["episodes"][:5]
    _resummarize(doc)


def _env_options(doc):
    doc["env_kwargs"] = {"num_points": 64}


def _robot_file(doc):
    doc["cells"][0]["robot_file"] = {"path": "/tmp/hand.urdf", "sha256": SHA}


def _error_success(doc):
    doc["cells"][0]["episodes"][0]["error"] = "RuntimeError: boom"


def _schema(doc):
    doc["protocol"]["episodes_per_cell"] = "ten"


HOSTILE = [
    ("results not JSON", "{not json", META, "not a UTF-8 JSON file"),
    ("results a list", "[]", META, "not a JSON object"),
    ("metadata not JSON", None, "nope", "not a UTF-8 JSON file"),
    ("metadata without authors", None, {k: v for k, v in META.items() if k != "authors"}, "'authors' is a required"),
    ("metadata with an extra field", None, _meta(rank=1), "Additional properties"),
    ("javascript link", None, _meta(paper="javascript:alert(1)"), "field paper"),
    ("ftp link", None, _meta(code="ftp://example.org/x"), "field code"),
    ("link with a quote", None, _meta(code='https://example.org/"onmouseover="x'), "field code"),
    ("empty method", None, _meta(method=""), "field method"),
    ("authors not a list", None, _meta(authors="A. Author"), "field authors"),
    ("bidi override in a name", None, _meta(method="good\u202eevil"), "control or format characters"),
    ("schema violation", _doc(_schema), META, "does not match the results schema at protocol/episodes_per_cell"),
    ("inflated summary", _doc(_inflate), META, "summary says successes"),
    ("seed twice", _doc(_duplicate_seed), META, "duplicate seeds"),
    ("custom protocol", _doc(_custom), META, "only grid or matrix"),
    ("not the evaluation seeds", _doc(_shift_seeds), META, "canonical evaluation seeds"),
    ("too few episodes", _doc(_few_episodes), META, "fewer than 10"),
    ("env options", _doc(_env_options), META, "env options"),
    ("two agents", _doc(_two_agents), META, "2 agents"),
    ("a grid cell missing", _doc(_drop_cell), META, "cells are not the grid's"),
    ("a foreign cell", _doc(_swap_cell), META, "cells are not the grid's"),
    ("imported robot", _doc(_robot_file), META, "imported robot file"),
    ("error counted as success", _doc(_error_success), META, "has an error yet counts as a success"),
]


@pytest.mark.parametrize("why,doc,meta,reason", HOSTILE, ids=[h[0] for h in HOSTILE])
def test_hostile_submission_is_refused_with_its_reason(tmp_path, why, doc, meta, reason):
    results_path, meta_path = _write(tmp_path, grid_doc() if doc is None else doc, meta)
    with pytest.raises(SubmissionError, match=reason.replace("(", r"\(").replace(")", r"\)")):
        validate(results_path, meta_path, filed=[])


def test_oversized_files_are_refused_before_parsing(tmp_path, monkeypatch):
    results_path, meta_path = _write(tmp_path, grid_doc(), META)
    monkeypatch.setattr(submission, "MAX_RESULTS_BYTES", 1000)
    with pytest.raises(SubmissionError, match="over the 1000-byte limit"):
        validate(results_path, meta_path, filed=[])
    meta_path.write_text(json.dumps(_meta(method="x" * 70, authors=["y" * 90] * 200)))
    with pytest.raises(SubmissionError, match="byte limit"):
        validate(results_path, meta_path, filed=[])


def test_genuine_submission_is_filed_and_duplicates_and_resubmissions_are_refused(tmp_path):
    folder = tmp_path / "submissions"
    results_path, meta_path = _write(tmp_path, grid_doc(), META)
    genuine = validate(results_path, meta_path, filed=[])
    path = file(genuine, folder)
    assert path.parent == folder and path.stem == genuine.id and genuine.id.startswith("my-method-")
    filed = load_all(folder)
    assert [s.id for s in filed] == [genuine.id]
    with pytest.raises(SubmissionError, match="duplicate"):  # the same outcomes under another name
        validate(results_path, _write(tmp_path, grid_doc(), _meta(method="Renamed"), "b")[1], filed=filed)
    other_outcomes = _write(tmp_path, grid_doc(wins=4, checkpoint="cd" * 32), META, "c")
    with pytest.raises(SubmissionError, match="re-submission: method"):
        validate(*other_outcomes, filed=filed)
    same_checkpoint = _write(tmp_path, grid_doc(wins=5), _meta(method="Another"), "d")
    with pytest.raises(SubmissionError, match="re-submission: agent"):
        validate(*same_checkpoint, filed=filed)
    validate(*_write(tmp_path, grid_doc(wins=6, checkpoint="ef" * 32), _meta(method="Another"), "e"), filed=filed)
    # the same method and checkpoint on the other protocol is its matrix entry, not a re-submission
    matrix = validate(*_write(tmp_path, grid_doc(kind="matrix"), META, "f"), filed=filed)
    assert matrix.protocol == "matrix" and matrix.agent["checkpoint"] == genuine.agent["checkpoint"]


def test_file_names_come_from_the_content_never_from_the_submitter(tmp_path):
    results_path, meta_path = _write(tmp_path, grid_doc(), _meta(method="../../etc/passwd"))
    sub = validate(results_path, meta_path, filed=[])
    path = file(sub, tmp_path / "subs")
    assert path.parent == tmp_path / "subs" and path.name.startswith("etc-passwd-")
    data = json.loads(path.read_text())
    data["results"]["cells"][0]["episodes"][0]["success"] = not data["results"]["cells"][0]["episodes"][0]["success"]
    data["results"]["cells"][0]["summary"] = R.summarize(data["results"]["cells"][0]["episodes"])
    path.write_text(json.dumps(data))  # edited after filing: the id no longer matches
    with pytest.raises(SubmissionError, match="does not match its content"):
        load_all(tmp_path / "subs")


def test_agent_is_picked_from_a_run_of_several(tmp_path):
    doc = grid_doc()
    _two_agents(doc)
    results_path, meta_path = _write(tmp_path, doc, META)
    assert validate(results_path, meta_path, agent="other", filed=[]).agent["name"] == "other"
    with pytest.raises(SubmissionError, match="no agent 'kite'"):
        validate(results_path, meta_path, agent="kite", filed=[])


def test_site_escapes_names_ranks_privileged_apart_and_writes_markdown(tmp_path):
    hostile = validate(*_write(tmp_path, grid_doc(wins=2), _meta(method="<script>alert(1)</script>",
                                                                  authors=["<img src=x onerror=alert(2)>"])), filed=[])
    best = validate(*_write(tmp_path, grid_doc(agent="b", wins=8, checkpoint="cd" * 32), _meta(method="Best"), "b"),
                    filed=[])
    expert = validate(*_write(tmp_path, grid_doc(agent="expert", wins=10, privileged=True, checkpoint=None),
                              _meta(method="Scripted expert", paper=None, code=None), "c"), filed=[])
    written = site.build(tmp_path / "site", [hostile, best, expert])
    page = (tmp_path / "site" / "index.html").read_text()
    assert "<script>alert(1)" not in page and "&lt;script&gt;alert(1)&lt;/script&gt;" in page
    assert "<img src=x" not in page
    assert page.count("<script>") == 1  # the sorting script only
    ranked = page.split("privileged (not ranked)")[0]
    assert ranked.index("Best") < ranked.index("&lt;script&gt;") and "Scripted expert" not in ranked
    markdown = (tmp_path / "site" / "leaderboard.md").read_text()
    assert "| 1 | Best | b | 10 | 80.0 |" in markdown and "| * | Scripted expert |" in markdown
    assert any(p.suffix == ".png" for p in written)


def test_the_matrix_table_pools_each_task_and_the_heatmap_shows_its_cells(tmp_path):
    wins = {"CubePick": 2, "KeyboardPress": 5, "BottlePump": 9}
    matrix = validate(*_write(tmp_path, grid_doc(agent="m", wins=wins, kind="matrix"), _meta(method="Matrix method")),
                      filed=[])
    grid = validate(*_write(tmp_path, grid_doc(agent="g", wins=4), _meta(method="Grid method"), "g"), filed=[])
    written = site.build(tmp_path / "site", [matrix, grid])
    page = (tmp_path / "site" / "index.html").read_text()
    matrix_part = page.split("<h2>matrix</h2>")[1]
    assert matrix_part.count("all pairs</th>") == 3 and "&rarr;" not in matrix_part.split("</thead>")[0]
    # 42 CubePick cells at 2/10 pooled: 84/420, Wilson interval of the sums
    lo, hi = R.wilson_interval(84, 420)
    assert f'<td data-key="0.200000">20<br><span class="interval">[{100 * lo:.0f}-{100 * hi:.0f}]</span></td>' in matrix_part
    markdown = (tmp_path / "site" / "leaderboard.md").read_text()
    mean = 100 * (42 * 0.2 + 42 * 0.5 + 30 * 0.9) / 114
    assert ("| BottlePump (all pairs) | CubePick (all pairs) | KeyboardPress (all pairs) |" in markdown
            and f"| 1 | Matrix method | m | 10 | {mean:.1f} | 90 | 20 | 50 |" in markdown)
    assert "| 1 | Grid method | g | 10 | 40.0 | " + " | ".join(["40"] * 9) + " |" in markdown
    assert {p.name for p in written} >= {"heatmap-grid.png", "heatmap-matrix.png"}


def test_cli_submit_refuses_with_exit_2_and_files_a_genuine_one(tmp_path, capsys):
    folder = tmp_path / "subs"
    results_path, meta_path = _write(tmp_path, _doc(_custom), META)
    assert cli(["--dir", str(folder), "submit", str(results_path), "--meta", str(meta_path)]) == 2
    assert "refused: results protocol 'custom'" in capsys.readouterr().err
    results_path, meta_path = _write(tmp_path, grid_doc(), META)
    assert cli(["--dir", str(folder), "submit", str(results_path), "--meta", str(meta_path)]) == 0
    assert len(list(folder.glob("*.json"))) == 1
    assert cli(["--dir", str(folder), "verify", "no-such-id"]) == 2
    assert "no submission 'no-such-id'" in capsys.readouterr().err


def _browser_missing() -> str | None:
    from kite_leaderboard.browser import find_chromium

    try:
        import selenium  # noqa: F401
    except ImportError:
        return "selenium is not installed (pip install -e '.[test]')"
    if find_chromium() is None:
        return "no chromium/chromedriver on this machine (apt install chromium chromium-driver)"
    return None


@pytest.mark.skipif(_browser_missing() is not None, reason=str(_browser_missing()))
def test_built_page_loads_sorts_on_a_click_and_logs_no_errors_in_a_real_browser(tmp_path):
    from kite_leaderboard.browser import check_page

    subs = [validate(*_write(tmp_path, grid_doc(agent=f"a{w}", wins=w, checkpoint=f"{w:02d}" * 32),
                             _meta(method=f"Method {w}"), f"r{w}"), filed=[]) for w in (2, 9, 5)]
    site.build(tmp_path / "site", subs)
    result = check_page(tmp_path / "site" / "index.html", tmp_path / "shot.png")
    assert result.tables == 1 and result.rows == [3]
    assert result.sorted_descending and result.sorted_ascending
    assert result.console_errors == []
    assert (tmp_path / "shot.png").stat().st_size > 10_000


def test_shipped_leaderboard_holds_the_measured_agents_and_verify_reruns_them(tmp_path):
    from kite_leaderboard.cli import verify

    shipped = load_all()
    agents = {s.agent["name"] for s in shipped}
    assert {"kite", "oracle", "physics_retarget", "retarget", "joint_bc", "expert", "random"} <= agents
    random_sub = next(s for s in shipped if s.agent["name"] == "random")
    matches, lines = verify(random_sub.id, 2)
    assert matches == 2, lines
    # A copy claiming every episode succeeded in one step is filed elsewhere and caught.
    forged = copy.deepcopy(random_sub.results)
    for cell in forged["cells"]:
        for e in cell["episodes"]:
            e.update(success=True, failure=None, length=1)
        cell["summary"] = R.summarize(cell["episodes"])
    folder = tmp_path / "subs"
    file(validate(*_write(tmp_path, forged, _meta(method="Forged random")), filed=[]), folder)
    forged_id = load_all(folder)[0].id
    matches, lines = verify(forged_id, 2, folder=folder)
    assert matches == 0 and all(line.startswith("DIFFERS") for line in lines)
