"""The evaluation harness: Wilson intervals, the results schema and its checks, the journal,
determinism across workers, dead workers, interrupted and resumed runs, the CLI's errors.

Cells are cheap ones (KeyboardPress, and CubePick on the Gripper, whose grasp search
takes milliseconds) with small observations; the CLI's own defaults are tested apart."""

from __future__ import annotations

import copy
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

from kite_agents.evaluation import cells as C
from kite_agents.evaluation import cli, report
from kite_agents.evaluation import results as R
from kite_agents.evaluation.harness import Evaluation, evaluate
from kite_envs import seeds

SMALL = {"num_points": 64, "camera_resolution": 16}
DENSE = dict(SMALL, reward_type="dense")  # returns then depend on the whole trajectory
CELLS = [C.Cell("KeyboardPress", "WujiHand", "AllegroHand"), C.Cell("CubePick", "WujiHand", "Gripper")]
FAULTY = "kite_agents.evaluation.faults:FaultyAgent"


# ----------------------------------------------------------------------------- Wilson
def _wilson_reference(k: int, n: int, z: float = 1.959963984540054) -> tuple[float, float]:
    """The Wilson interval as the two roots p of (k/n - p)^2 = z^2 p (1 - p) / n, i.e.
    (1 + z^2/n) p^2 - (2 k/n + z^2/n) p + (k/n)^2 = 0 (an independent route to the bounds)."""
    phat = k / n
    roots = np.sort(np.roots([1 + z * z / n, -(2 * phat + z * z / n), phat * phat]).real)
    return float(max(roots[0], 0.0)), float(min(roots[1], 1.0))


@pytest.mark.parametrize("k,n,published", [
    (0, 10, (0.0, 0.2775)), (5, 10, (0.2366, 0.7634)), (10, 10, (0.7225, 1.0)), (95, 100, (0.8882, 0.9785)),
    (1, 1, (0.2065, 1.0)),
])
def test_wilson_bounds_match_the_reference_formula_and_published_values(k, n, published):
    lo, hi = R.wilson_interval(k, n)
    ref = _wilson_reference(k, n)
    assert lo == pytest.approx(ref[0], abs=1e-7) and hi == pytest.approx(ref[1], abs=1e-7)
    assert (round(lo, 4), round(hi, 4)) == published
    assert 0.0 <= lo <= k / n <= hi <= 1.0


def test_wilson_edge_cases():
    assert R.wilson_interval(0, 0) == (0.0, 1.0)
    assert R.wilson_interval(0, 100)[0] == 0.0 and R.wilson_interval(100, 100)[1] == 1.0
    with pytest.raises(ValueError):
        R.wilson_interval(11, 10)


# ----------------------------------------------------------------------------- a real results file
def _rollout(env_id: str, agent_name: str, seed: int, env_kwargs: dict) -> tuple[bool, float, int]:
    from kite_agents import make_agent

    env = gym.make(env_id, **env_kwargs)
    agent = make_agent(agent_name, env)
    obs, info = env.reset(seed=seed)
    agent.reset(seed)
    total, steps, done = 0.0, 0, False
    while not done:
        obs, reward, terminated, truncated, info = env.step(agent.act(obs))
        total, steps, done = total + float(reward), steps + 1, terminated or truncated
    env.close()
    return bool(info["is_success"]), total, steps


@pytest.fixture(scope="module")
def real_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("run") / "results.json"
    spec = Evaluation(agents=[("expert", {}), ("random", {})], cells=CELLS, episodes=4, env_kwargs=DENSE)
    doc = evaluate(spec, out, workers=0, progress=False, command="test")
    return out, doc


def test_real_results_file_validates_and_says_what_ran(real_run):
    out, doc = real_run
    assert R.read_results(out) == doc
    assert [(c["agent"], c["task"], c["target"]) for c in doc["cells"]] == [
        ("expert", "KeyboardPress", "AllegroHand"), ("expert", "CubePick", "Gripper"),
        ("random", "KeyboardPress", "AllegroHand"), ("random", "CubePick", "Gripper")]
    for cell in doc["cells"]:
        assert [e["seed"] for e in cell["episodes"]] == list(range(seeds.EVAL_SEED_START, seeds.EVAL_SEED_START + 4))
        assert cell["env_id"] == f"KITE/{cell['task']}-{cell['target']}-v0"
    assert all(e["error"] is None for c in doc["cells"] for e in c["episodes"])
    for cell in doc["cells"]:
        for e in cell["episodes"]:
            assert (e["failure"] is None) == e["success"] and (e["failure"] is None or len(e["failure"]) > 0)
            assert 0 < e["length"] <= gym.spec(cell["env_id"]).max_episode_steps
            if e["failure"] == "time limit":
                assert e["length"] == gym.spec(cell["env_id"]).max_episode_steps
        # the harness's record of an episode is what a plain rollout of that seed gives
        first = cell["episodes"][0]
        assert (first["success"], first["return"], first["length"]) == _rollout(cell["env_id"], cell["agent"],
                                                                                 first["seed"], DENSE)
    agents = {a["name"]: a for a in doc["agents"]}
    assert agents["expert"]["privileged"] and not agents["random"]["privileged"]
    assert doc["protocol"] == {"kind": "custom", "episodes_per_cell": 4, "first_seed": seeds.EVAL_SEED_START,
                               "last_seed": seeds.EVAL_SEED_START + 3, "train_seeds_allowed": False}
    assert doc["env_kwargs"] == DENSE


def _tampered(doc, change):
    bad = copy.deepcopy(doc)
    change(bad)
    return bad


@pytest.mark.parametrize("change,message", [
    (lambda d: d["cells"][2]["summary"].update(rate=0.5), "summary rate 0.5 disagrees"),
    (lambda d: d["cells"][2]["summary"].update(wilson=[0.0, 0.9]), "Wilson interval"),
    (lambda d: d["cells"][0]["episodes"][1].update(seed=d["cells"][0]["episodes"][0]["seed"]), "duplicate seeds"),
    (lambda d: (d["cells"][2]["episodes"].pop(), d["cells"][2].update(summary=R.summarize(d["cells"][2]["episodes"]))),
     "seeds differ from the protocol"),
    (lambda d: d["cells"].append(copy.deepcopy(d["cells"][0])), "appears twice"),
    (lambda d: d["cells"][0].update(agent="kite"), "agent 'kite' is not in 'agents'"),
    (lambda d: d["cells"][0].update(env_id="KITE/CubePick-AllegroHand-v0"), "is not that of its task and target"),
    (lambda d: d.pop("agents"), "'agents' is a required property"),
    (lambda d: d["cells"][0]["episodes"][0].update(length=-1), "does not match the results schema at cells/0/episodes/0/length"),
    (lambda d: d["cells"][0]["summary"].update(rate=1.5), "does not match the results schema"),
])
def test_tampered_results_are_rejected(real_run, tmp_path, change, message):
    _, doc = real_run
    bad = _tampered(doc, change)
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(bad))
    with pytest.raises(R.ResultsError, match="bad.json") as err:
        R.read_results(path)
    assert message in str(err.value)
    with pytest.raises(R.ResultsError, match="refusing to write"):
        R.write_results(bad, tmp_path / "never.json")
    assert not (tmp_path / "never.json").exists()


@pytest.mark.parametrize("where", ["summary", "episode"])
def test_a_summary_disagreeing_with_its_episodes_is_rejected(real_run, tmp_path, where):
    _, doc = real_run
    bad = copy.deepcopy(doc)
    cell = bad["cells"][0]
    k = cell["summary"]["successes"]
    if where == "summary":
        cell["summary"]["successes"] = k + 1 if k < 4 else k - 1
        message = f"summary says successes = {cell['summary']['successes']} but its episodes give {k}"
    else:  # an episode's success flipped, summary left alone
        cell["episodes"][1].update(success=not cell["episodes"][1]["success"], failure=None, error=None)
        message = f"summary says successes = {k} but its episodes give {sum(e['success'] for e in cell['episodes'])}"
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(bad))
    with pytest.raises(R.ResultsError) as err:
        R.read_results(path)
    assert message in str(err.value)


def test_schema_is_shipped_and_not_json_is_a_clear_error(tmp_path):
    assert R.schema()["properties"]["schema_version"] == {"const": 1}
    path = tmp_path / "x.json"
    path.write_text("{not json")
    with pytest.raises(R.ResultsError, match="not a JSON file"):
        R.read_results(path)


def test_table_and_heatmap(real_run, tmp_path):
    doc = copy.deepcopy(real_run[1])
    for cell, wins in zip(doc["cells"], (3, 4, 0, 1)):  # set outcomes, so the table's figures are known
        for i, e in enumerate(cell["episodes"]):
            e.update(success=i < wins, failure=None if i < wins else "time limit", error=None)
        cell["summary"] = R.summarize(cell["episodes"])
    R.check_results(doc)
    table = report.markdown_table(doc)
    lines = table.splitlines()
    assert lines[0] == "| task | source → target | expert* | random |"
    assert lines[2] == "| KeyboardPress | WujiHand → AllegroHand | 75 % [30–95] 3/4 | 0 % [0–49] 0/4 |"
    assert lines[3] == "| CubePick | WujiHand → Gripper | 100 % [51–100] 4/4 | 25 % [5–70] 1/4 |"
    assert "* privileged" in table and "not the benchmark's defaults" in table
    paper = report.markdown_table(doc, layout="agents").splitlines()  # a row per agent, as the paper's table
    assert paper[0] == "| agent | KeyboardPress WujiHand → AllegroHand | CubePick WujiHand → Gripper |"
    assert paper[2] == "| expert* | 75 % [30–95] 3/4 | 100 % [51–100] 4/4 |"
    assert paper[3] == "| random | 0 % [0–49] 0/4 | 25 % [5–70] 1/4 |"
    png = report.heatmap(doc, tmp_path / "h.png")
    import matplotlib.image

    image = matplotlib.image.imread(png)
    assert image.ndim == 3 and image.shape[0] > 100 and image.shape[1] > 100


def test_heatmap_of_many_cells_has_a_panel_per_agent_and_task(real_run, tmp_path):
    import matplotlib.image

    doc = copy.deepcopy(real_run[1])
    names = ["Gripper", "WujiHand", "AllegroHand", "Composite", "BarrettHand", "ShadowHand"]
    template = doc["cells"][0]
    doc["cells"] = [dict(template, agent=a, task=t, source=s, target=g)
                    for a in ("expert", "random") for t in ("CubePick", "KeyboardPress") for s in names for g in names
                    if s != g]
    assert len(doc["cells"]) > report.MAX_STRIP_CELLS
    image = matplotlib.image.imread(report.heatmap(doc, tmp_path / "m.png"))
    height, width = image.shape[:2]
    assert min(width, height) > 400 and width < 3 * height  # 2 x 2 panels of 6 x 6, not a strip of 60 columns


def _few_shot_doc(agent: str, n: int, wins: int, source: str, target: str, episodes: int = 20) -> dict:
    option = {"kite": "target_demos", "joint_bc": "demos"}[agent]
    summary = {"episodes": episodes, "successes": wins, "errors": 0, "rate": wins / episodes,
               "wilson": list(R.wilson_interval(wins, episodes))}
    return {"agents": [{"name": agent, "options": {option: n} if n else {}}],
            "cells": [{"agent": agent, "task": "KeyboardPress", "source": source, "target": target, "summary": summary}]}


def test_few_shot_table_says_where_target_demos_change_kite(tmp_path):
    docs = [_few_shot_doc("kite", 0, 20, "WujiHand", "AllegroHand"), _few_shot_doc("kite", 10, 12, "WujiHand", "AllegroHand"),
            _few_shot_doc("kite", 50, 17, "WujiHand", "AllegroHand"),
            _few_shot_doc("joint_bc", 10, 3, "AllegroHand", "AllegroHand")]  # in-domain: found by (task, target)
    table = report.few_shot_table(docs).splitlines()
    assert table[0] == ("| task | source → target | kite N=0 | kite N=10 | kite N=50 | joint_bc N=10 | "
                        "kite with N vs zero-shot |")
    # 12/20 [39-78] lies below 20/20 [84-100]; 17/20 [64-95] overlaps it
    assert table[2] == ("| KeyboardPress | WujiHand → AllegroHand | 100 % [84–100] 20/20 | 60 % [39–78] 12/20 | "
                        "85 % [64–95] 17/20 | 15 % [5–36] 3/20 | 10: lower, 50: same |")
    import matplotlib.image

    image = matplotlib.image.imread(report.few_shot_plot(docs, tmp_path / "fs.png"))
    assert image.shape[0] > 100 and image.shape[1] > 100
    with pytest.raises(ValueError, match="two kite runs with N = 10"):
        report.few_shot_table(docs + [_few_shot_doc("kite", 10, 1, "WujiHand", "AllegroHand")])
    with pytest.raises(ValueError, match="without the kite runs of its cell"):
        report.few_shot_table(docs + [_few_shot_doc("joint_bc", 10, 1, "BarrettHand", "BarrettHand")])


# ----------------------------------------------------------------------------- journal
def test_journal_torn_line_duplicates_and_a_different_run(real_run, tmp_path):
    out, doc = real_run
    journal = R.journal_path(out)
    assert journal == out.with_name("results.journal.jsonl")
    header, lines = R.read_journal(journal)
    assert len(lines) == 16 and header["protocol"] == doc["protocol"]
    copy_path = tmp_path / "j.journal.jsonl"
    text = journal.read_text()
    copy_path.write_text(text + text.splitlines()[1][:40])  # a last line cut short by a kill
    assert len(R.read_journal(copy_path)[1]) == 16
    resumed = R.Journal.resume(copy_path, header)
    resumed.close()
    assert copy_path.read_text() == text  # the torn tail is cut before appending
    copy_path.write_text(text + text.splitlines()[1] + "\n")
    with pytest.raises(R.ResultsError, match="appears twice"):
        R.read_journal(copy_path)
    copy_path.write_text(text.replace('"seed": ', '"seed": "x', 1))
    with pytest.raises(R.ResultsError, match="line 2"):
        R.read_journal(copy_path)
    copy_path.write_text(text)
    other = dict(header, env_kwargs={})
    with pytest.raises(R.ResultsError, match="different evaluation.*env_kwargs"):
        R.Journal.resume(copy_path, other)


def test_existing_output_is_not_overwritten_silently(real_run):
    out, _ = real_run
    spec = Evaluation(agents=[("expert", {})], cells=CELLS[:1], episodes=1, env_kwargs=SMALL)
    with pytest.raises(FileExistsError, match="--resume"):
        evaluate(spec, out, workers=0, progress=False)


# ----------------------------------------------------------------------------- determinism, dead workers
def test_same_outcomes_inline_one_and_two_workers(real_run, tmp_path):
    _, inline = real_run
    spec = Evaluation(agents=[("expert", {}), ("random", {})], cells=CELLS, episodes=4, env_kwargs=DENSE)
    one = evaluate(spec, tmp_path / "w1.json", workers=1, progress=False, command="test")
    two = evaluate(spec, tmp_path / "w2.json", workers=2, progress=False, command="test")
    assert (one["run"]["backend"], one["run"]["workers"], two["run"]["workers"]) == ("local", 1, 2)
    assert R.outcomes(one) == R.outcomes(inline) == R.outcomes(two)
    assert all(e["error"] is None for c in inline["cells"] for e in c["episodes"])
    # the dense returns really differ between seeds, so equal files are not equal by accident
    returns = [e["return"] for c in inline["cells"] if c["agent"] == "random" for e in c["episodes"]]
    assert len(set(returns)) == len(returns)


def test_a_sigkilled_worker_costs_only_its_episode(tmp_path):
    fault_seed = seeds.EVAL_SEED_START + 2
    agents = [("random", {}), (FAULTY, {"fault_seed": fault_seed, "once_file": str(tmp_path / "once")})]
    spec = Evaluation(agents=agents, cells=CELLS[:1], episodes=5, env_kwargs=DENSE)
    doc = evaluate(spec, tmp_path / "once.json", workers=2, progress=False)
    random, faulty = (c["episodes"] for c in doc["cells"])
    assert (tmp_path / "once").exists()  # the worker did die once; the retry ran the episode
    assert R.outcomes({"cells": [{"episodes": random}]}) == R.outcomes({"cells": [{"episodes": faulty}]})

    always = [("random", {}), (FAULTY, {"fault_seed": fault_seed})]
    spec = Evaluation(agents=always, cells=CELLS[:1], episodes=5, env_kwargs=DENSE)
    doc = evaluate(spec, tmp_path / "always.json", workers=2, progress=False)
    random, faulty = (c["episodes"] for c in doc["cells"])
    errors = {e["seed"]: e["error"] for e in faulty if e["error"]}
    assert list(errors) == [fault_seed]
    assert "died during this episode 2 times" in errors[fault_seed] and "SIGKILL" in errors[fault_seed]
    same = [(r["seed"], r["return"]) for r in random if r["seed"] != fault_seed]
    assert same == [(f["seed"], f["return"]) for f in faulty if f["seed"] != fault_seed]
    assert doc["cells"][1]["summary"]["errors"] == 1 and doc["cells"][1]["summary"]["episodes"] == 5
    assert len(R.read_journal(R.journal_path(tmp_path / "always.json"))[1]) == 10


def test_an_agent_exception_is_recorded_not_fatal(tmp_path):
    spec = Evaluation(agents=[(FAULTY, {"fault_seed": seeds.EVAL_SEED_START, "fault": "raise"})], cells=CELLS[:1],
                      episodes=2, env_kwargs=SMALL)
    doc = evaluate(spec, tmp_path / "r.json", workers=0, progress=False)
    first, second = doc["cells"][0]["episodes"]
    assert first["error"].startswith("RuntimeError: deliberate fault at seed 10000000, step 2") and not first["success"]
    assert second["error"] is None and second["length"] > 0


# ----------------------------------------------------------------------------- interrupted runs
def _cli(*args: str) -> list[str]:
    return [sys.executable, "-m", "kite_agents.evaluation.cli", *args]


def _slow_run_args(out: Path) -> list[str]:
    return ["--agent", FAULTY, "--agent-opt", "step_delay_s=0.002", "--task", "keyboardpress", "--source", "wuji",
            "--target", "ALLEGRO", "--episodes", "6", "--workers", "1", "--quiet", "--out", str(out),
            "--env-opt", "num_points=64", "--env-opt", "camera_resolution=16", "--env-opt", "reward_type=dense"]


def _wait_for_lines(path: Path, count: int, proc: subprocess.Popen, timeout: float = 120.0) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if path.exists() and path.read_text().count("\n") >= count + 1:
            return
        if proc.poll() is not None:
            raise AssertionError(f"the run ended before it could be interrupted: {proc.communicate()}")
        time.sleep(0.05)
    raise AssertionError("the run did not journal episodes in time")


def test_resume_after_a_killed_run_reproduces_the_uninterrupted_file(tmp_path):
    full = tmp_path / "full.json"
    assert cli.main(_slow_run_args(full)) == 0

    cut = tmp_path / "cut.json"
    proc = subprocess.Popen(_cli(*_slow_run_args(cut)), stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    _wait_for_lines(R.journal_path(cut), 2, proc)
    proc.send_signal(signal.SIGKILL)
    proc.communicate()
    assert not cut.exists()
    _, done = R.read_journal(R.journal_path(cut))
    assert 2 <= len(done) < 6

    assert cli.main([*_slow_run_args(cut), "--resume"]) == 0
    resumed, uninterrupted = R.read_results(cut), R.read_results(full)
    assert resumed["run"]["resumed_episodes"] == len(done)
    assert R.outcomes(resumed) == R.outcomes(uninterrupted)
    assert all(e["error"] is None and e["length"] > 0 for c in resumed["cells"] for e in c["episodes"])
    assert len(R.read_journal(R.journal_path(cut))[1]) == 6


def test_ctrl_c_leaves_a_valid_journal_and_says_how_to_resume(tmp_path):
    out = tmp_path / "int.json"
    # A shell without job control starts background jobs with SIGINT ignored, and a child
    # inherits that (Python then installs no KeyboardInterrupt): give it the default, as a terminal would.
    proc = subprocess.Popen(_cli(*_slow_run_args(out)), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    _wait_for_lines(R.journal_path(out), 2, proc)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130
    assert "interrupted" in err and "--resume" in err
    header, lines = R.read_journal(R.journal_path(out))
    assert 2 <= len(lines) < 6 and R.journal_path(out).read_text().endswith("\n")
    assert not out.exists()


# ----------------------------------------------------------------------------- the CLI
def _run_cli(capsys, *args: str) -> tuple[int, str, str]:
    code = cli.main(list(args))
    captured = capsys.readouterr()
    return code, captured.out, captured.err


@pytest.mark.parametrize("args,expected", [
    (["--agent", "kyte", "--task", "CubePick", "--source", "gripper", "--target", "wuji"],
     ["unknown agent 'kyte'", "expert", "random"]),
    (["--agent", "expert", "--task", "CubePick", "--source", "gripper", "--target", "wuji2"],
     ["unknown embodiment 'wuji2'", "WujiHand", "AllegroHand", "Gripper"]),
    (["--agent", "expert", "--task", "CupPick", "--source", "gripper", "--target", "wuji"],
     ["unknown task 'CupPick'", "CubePick", "KeyboardPress", "BottlePump"]),
    (["--agent", "expert", "--task", "CubePick", "--source", "gripper", "--target", "wuji", "--seed", "5"],
     ["overlap the training/demonstration seeds", "--allow-train-seeds"]),
    (["--agent", "random", "--agent-opt", "noise=1", "--task", "CubePick", "--target", "wuji"],
     ["does not take option(s) noise"]),
    (["--agent", "expert", "--grid", "--task", "CubePick"], ["give one of --grid, --matrix"]),
    (["--agent", "expert", "--grid", "--validation", "--seed", "2000100"], ["pass --seed or --validation, not both"]),
    (["--agent", "expert"], ["say what to evaluate"]),
])
def test_cli_errors_name_the_valid_choices(capsys, tmp_path, args, expected):
    code, out, err = _run_cli(capsys, *args, "--out", str(tmp_path / "r.json"), "--quiet")
    assert code == 2 and out == ""
    for text in expected:
        assert text in err
    assert not (tmp_path / "r.json").exists()


def test_cli_an_agent_without_a_checkpoint_names_the_training_command(capsys, tmp_path):
    code, out, err = _run_cli(capsys, "--agent", "kite_agents.evaluation.faults:untrained_agent", "--task", "CubePick",
                              "--source", "gripper", "--target", "wuji", "--quiet", "--out", str(tmp_path / "r.json"))
    assert code == 2 and out == ""
    assert "no checkpoint for source 'Gripper' on task 'CubePick'" in err
    assert "train one with: kite-train --task CubePick --source Gripper" in err
    assert not R.journal_path(tmp_path / "r.json").exists()  # refused before any episode


def test_cli_runs_a_cell_and_writes_table_results_and_heatmap(capsys, tmp_path):
    args = ["--agents", "Expert,random", "--task", "KeyboardPress", "--source", "WUJI", "--target", "allegro",
            "--episodes", "2", "--workers", "0", "--quiet", "--env-opt", "num_points=64",
            "--env-opt", "camera_resolution=16", "--out", str(tmp_path / "r.json"), "--table", str(tmp_path / "t.md"),
            "--heatmap", str(tmp_path / "h.png")]
    code, out, err = _run_cli(capsys, *args)
    assert code == 0, err
    doc = R.read_results(tmp_path / "r.json")
    row = " | ".join(report.format_rate(c["summary"]) for c in doc["cells"])
    assert f"| KeyboardPress | WujiHand → AllegroHand | {row} |" in out.splitlines()
    assert all(c["summary"]["episodes"] == 2 for c in doc["cells"])
    assert (tmp_path / "t.md").read_text().strip() == out.strip()
    assert doc["command"].startswith("kite-eval --agents Expert,random --task KeyboardPress")
    assert [a["name"] for a in doc["agents"]] == ["expert", "random"]
    assert (tmp_path / "h.png").stat().st_size > 1000


def test_cli_defaults_are_the_benchmarks():
    args = cli.build_parser().parse_args(["--agent", "expert", "--task", "CubePick", "--target", "wuji"])
    assert (args.episodes, args.env_opt, args.backend) == (seeds.EVAL_EPISODES, [], "local")
    spec = cli._spec(args)
    assert spec.first_seed == seeds.EVAL_SEED_START
    assert spec.env_kwargs == {} and spec.cells == [C.Cell("CubePick", None, "WujiHand")]


def test_cli_validation_runs_on_the_validation_seeds_apart_from_training_and_evaluation():
    args = cli.build_parser().parse_args(["--agent", "expert", "--task", "CubePick", "--target", "wuji", "--validation"])
    spec = cli._spec(args)
    assert spec.first_seed == seeds.VALIDATION_SEED_START == seeds.VALIDATION_SEEDS[0]
    assert seeds.TRAIN_SEED_END <= seeds.VALIDATION_SEEDS[0] and seeds.VALIDATION_SEEDS[-1] < seeds.EVAL_SEEDS[0]


def test_videos_of_the_first_episodes(tmp_path):
    import imageio.v2 as imageio

    spec = Evaluation(agents=[("expert", {})], cells=CELLS[:1], episodes=2, env_kwargs=SMALL)
    doc = evaluate(spec, tmp_path / "r.json", workers=0, progress=False, video_dir=tmp_path / "videos",
                   video_episodes=1)
    videos = sorted((tmp_path / "videos").rglob("*.mp4"))
    assert [v.relative_to(tmp_path / "videos").as_posix() for v in videos] == [
        "expert/KeyboardPress-WujiHand-to-AllegroHand-seed10000000.mp4"]
    reader = imageio.get_reader(videos[0])
    frames = [reader.get_data(i) for i in range(reader.count_frames())]
    assert len(frames) == doc["cells"][0]["episodes"][0]["length"] + 1  # the reset frame and one per step
    assert frames[0].shape == (360, 480, 3) and np.std(frames[0]) > 5  # a picture, not a blank frame


# ----------------------------------------------------------------------------- cells
def test_grid_names_a_missing_env_id(monkeypatch):
    monkeypatch.setattr(C, "GRID", (("CubePick", "Gripper", "NoSuchHand"), ("CubePick", "Gripper", "WujiHand")))
    with pytest.raises(LookupError, match=r"--grid needs env ids that are not registered: KITE/CubePick-NoSuchHand-v0"):
        C.grid_cells()


def test_grid_is_the_papers_nine_settings():
    assert len(C.GRID) == 9 and len(set(C.GRID)) == 9
    assert {t for t, _, _ in C.GRID} == {"CubePick", "KeyboardPress", "BottlePump"}
    assert {(s, g) for t, s, g in C.GRID if t == "CubePick"} == {("Gripper", "BarrettHand"), ("Gripper", "AllegroHand"),
                                                                 ("Gripper", "WujiHand")}


def test_matrix_follows_the_registry(monkeypatch):
    import kite_envs
    from kite_envs import embodiments

    cells = C.matrix_cells()
    expect = {(t, s, g) for t in kite_envs.TASKS for s in embodiments.names() for g in embodiments.names()
              if s != g and f"KITE/{t}-{s}-v0" in gym.registry and f"KITE/{t}-{g}-v0" in gym.registry}
    assert {c.key for c in cells} == expect and len(cells) == len(expect) > 0
    dropped = "KITE/KeyboardPress-AllegroHand-v0"
    monkeypatch.delitem(gym.registry, dropped)
    fewer = {c.key for c in C.matrix_cells()}
    assert fewer == {k for k in expect if not (k[0] == "KeyboardPress" and "AllegroHand" in k[1:])}


def test_imported_robot_target_reaches_the_workers(capsys, tmp_path):
    from kite_envs.embodiments.examples import three_finger_urdf

    robot = three_finger_urdf(tmp_path)
    args = ["--agent", "random", "--task", "KeyboardPress", "--source", "wuji", "--target-file", str(robot),
            "--episodes", "2", "--workers", "2", "--quiet", "--env-opt", "num_points=64",
            "--env-opt", "camera_resolution=16", "--out", str(tmp_path / "r.json")]
    code, out, err = _run_cli(capsys, *args)
    assert code == 0, err
    cell = R.read_results(tmp_path / "r.json")["cells"][0]
    assert (cell["target"], cell["env_id"]) == ("ThreeFingerHand", "KITE/KeyboardPress-ThreeFingerHand-v0")
    assert cell["robot_file"]["path"] == str(robot.resolve()) and len(cell["robot_file"]["sha256"]) == 64
    assert [e["error"] for e in cell["episodes"]] == [None, None]  # the spawned workers registered it too


# ----------------------------------------------------------------------------- kite-bench eval
def test_kite_bench_finds_the_eval_section_without_importing_kite_agents(monkeypatch):
    probe = ("import sys, kite_envs.bench.cli as c; assert 'eval' in c.SECTIONS, sorted(c.SECTIONS); "
             "print(sorted(m for m in sys.modules if m.startswith('kite_agents')))")
    done = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "[]"  # found through its entry point, imported only when it runs

    from kite_agents.evaluation import bench

    cell = C.Cell("KeyboardPress", "WujiHand", "AllegroHand")
    monkeypatch.setattr(bench, "grid_split", lambda: ([cell], ["CubePick Gripper -> BarrettHand"]))
    result = bench.run(quick=True, episodes=3)
    assert result["same_outcomes"] and set(result["runs"]) == {"1", "2"}
    assert all(r["episodes"] == 3 and r["wall_s"] > 0 for r in result["runs"].values())
    table = bench.format_table(result)
    assert result["machine_ceiling_2_vs_1"] > 0
    assert "2 vs 1 workers:" in table and "machine's ceiling" in table
    assert "not registered yet: CubePick Gripper -> BarrettHand" in table


def test_scheduler_keeps_workers_on_cells_and_helps_only_where_it_pays():
    from kite_agents.evaluation.runner import Episode, Job, Scheduler

    jobs = [Job("expert", "{}", "CubePick", "Gripper", t, None, "{}") for t in ("WujiHand", "AllegroHand")]
    scheduler = Scheduler.of([Episode(j, s) for j in jobs for s in range(6)])
    a, b = scheduler.take(0), scheduler.take(1)
    assert (a.job, b.job) == (jobs[0], jobs[1])  # two workers, two different cells
    scheduler.done(b, 10.0, first=True)  # a slow first episode: a 9.9 s set-up, then 0.1 s episodes
    b = scheduler.take(1)
    assert b.job == jobs[1] and b.seed == 1  # stays on its cell
    scheduler.done(b, 0.1)
    b = scheduler.take(1)
    scheduler.done(a, 0.2, first=True)
    for _ in range(5):
        scheduler.done(scheduler.take(0), 0.2)
    assert scheduler.take(0) is None  # 3 episodes of 0.1 s left in cell 2: not worth its 9.9 s set-up
    scheduler.done(b, 0.1)
    assert scheduler.take(0) is None  # between two of its owner's episodes the cell is not free for others
    b = scheduler.take(1)
    assert b.job == jobs[1]
    scheduler.done(b, 0.1)
    for _ in range(2):
        scheduler.done(scheduler.take(1), 0.1)
    assert scheduler.take(1) is None and scheduler.take(0) is None and len(scheduler) == 0
    moved = Scheduler.of([Episode(jobs[0], s) for s in range(3)] + [Episode(jobs[1], s) for s in range(2)])
    for seed in range(3):
        episode = moved.take(0)
        assert (episode.job, episode.seed) == (jobs[0], seed)
        moved.done(episode, 0.1, first=seed == 0)
    assert moved.take(0).job == jobs[1]  # its cell is done: it opens the next one
    big = Scheduler.of([Episode(jobs[0], s) for s in range(400)])
    first = big.take(0)
    big.done(first, 1.0, first=True)
    big.done(big.take(0), 0.1)
    helper = big.take(1)
    assert helper is not None and helper.job == jobs[0]  # 0.9 s set-up < 398 x 0.1 s left: help

    def helps(left: int) -> bool:  # one worker on a cell with a 9.9 s set-up and 0.1 s episodes
        s = Scheduler.of([Episode(jobs[0], seed) for seed in range(left + 2)])
        s.done(s.take(0), 10.0, first=True)
        s.done(s.take(0), 0.1)
        s.take(0)
        return s.take(1) is not None

    assert helps(120) and not helps(90)  # (W + S) / 2 < W exactly when S < W = left x 0.1 s


def test_workers_that_cannot_start_stop_the_run_with_the_reason(tmp_path):
    script = tmp_path / "no_main_guard.py"
    script.write_text(
        "import sys\n"
        "from kite_agents.evaluation.cells import Cell\n"
        "from kite_agents.evaluation.harness import Evaluation, evaluate\n"
        "spec = Evaluation(agents=[('random', {})], cells=[Cell('KeyboardPress', 'WujiHand', 'AllegroHand')],\n"
        "                  episodes=2, env_kwargs={'num_points': 64, 'camera_resolution': 16})\n"
        "evaluate(spec, sys.argv[1], workers=1, progress=False)  # no `if __name__ == '__main__':`\n")
    done = subprocess.run([sys.executable, str(script), str(tmp_path / "r.json")], capture_output=True, text=True,
                          timeout=120)
    assert done.returncode != 0
    assert "WorkerStartError: a worker process died before it could start (exit code 1" in done.stderr
    assert "__main__" in done.stderr.splitlines()[-1]


def test_agent_and_env_options_parse_as_json_and_target_one_agent():
    opts = cli._agent_options([FAULTY, "random"], [f"{FAULTY}:fault_seed=10000003", "at_step=4",
                                                   f"{FAULTY}:fault=raise", f"{FAULTY}:once_file=/tmp/x:y"])
    assert opts == [(FAULTY, {"fault_seed": 10000003, "at_step": 4, "fault": "raise", "once_file": "/tmp/x:y"}),
                    ("random", {"at_step": 4})]
    with pytest.raises(ValueError, match="agent 'expert' is not among --agents"):
        cli._agent_options(["random"], ["expert:x=1"])
    with pytest.raises(ValueError, match="expected KEY=VALUE"):
        cli._agent_options(["random"], ["noequals"])
    assert cli._env_options(["num_points=64", "reward_type=dense", "depth_noise=0.001"]) == {
        "num_points": 64, "reward_type": "dense", "depth_noise": 0.001}
    with pytest.raises(ValueError, match="--video"):
        cli._env_options(["render_mode=rgb_array"])


def test_results_of_agents_run_separately_merge_into_one_checked_file(real_run, tmp_path):
    doc = real_run[1]
    parts = []
    for agent in doc["agents"]:
        part = copy.deepcopy(doc)
        part["agents"] = [agent]
        part["cells"] = [c for c in part["cells"] if c["agent"] == agent["name"]]
        parts.append(part)
    merged = R.merge_results(parts)
    key = lambda c: (c["agent"], c["task"], c["source"], c["target"])  # noqa: E731
    assert sorted(map(key, merged["cells"])) == sorted(map(key, doc["cells"]))
    assert [a["name"] for a in merged["agents"]] == [a["name"] for a in doc["agents"]]
    with pytest.raises(R.ResultsError, match="is already in an earlier results file"):
        R.merge_results([parts[0], parts[0]])
    other = copy.deepcopy(parts[1])
    other["protocol"]["episodes_per_cell"] += 1
    with pytest.raises(R.ResultsError, match="differs from results 1 in protocol"):
        R.merge_results([parts[0], other])


def test_the_grid_run_a_task_at_a_time_merges_back_into_the_grid():
    # A researcher runs the grid's tasks on different machines: their per-task files
    # (protocol "custom") merge into one file of the grid protocol, the leaderboard's.
    grid = R.read_results(Path(__file__).parent.parent / "docs" / "bench" / "kite-grid-100.json")
    parts = []
    for task in ("BottlePump", "KeyboardPress", "CubePick"):  # any order
        part = copy.deepcopy(grid)
        part["protocol"]["kind"] = "custom"
        part["cells"] = [c for c in part["cells"] if c["task"] == task]
        parts.append(part)
    merged = R.merge_results(parts)
    assert merged["protocol"] == grid["protocol"] and merged["protocol"]["kind"] == "grid"
    assert R.outcomes(merged)["cells"] == R.outcomes(grid)["cells"]  # the grid's cell order, agent by agent
    assert R.merge_results(parts[:2])["protocol"]["kind"] == "custom"  # two tasks are not the grid
    changed = copy.deepcopy(parts[1])
    changed["agents"][0]["options"] = {"occlusion": False}
    with pytest.raises(R.ResultsError, match="agent 'kite' in results 2 differs from its earlier record in options"):
        R.merge_results([parts[0], changed, parts[2]])


def test_cells_re_run_after_a_change_replace_their_earlier_results_on_request():
    """``kite-eval --merge old.json again.json --replace``: the re-run cells take the old
    ones' places (the grid stays the grid, in its order), the other cells are untouched;
    without ``--replace`` the clash is an error that names the option."""
    grid = R.read_results(Path(__file__).parent.parent / "docs" / "bench" / "kite-grid-100.json")
    again = copy.deepcopy(grid)
    again["protocol"]["kind"] = "custom"
    again["cells"] = [c for c in again["cells"] if c["task"] == "BottlePump" and c["agent"] == "kite"]
    for cell in again["cells"]:
        cell["episodes"][0]["success"] = not cell["episodes"][0]["success"]
        cell["summary"] = R.summarize(cell["episodes"])
    with pytest.raises(R.ResultsError, match="--replace"):
        R.merge_results([grid, again])
    merged = R.merge_results([grid, again], replace=True)
    assert merged["protocol"]["kind"] == "grid" and len(merged["cells"]) == len(grid["cells"])
    keys = [(c["agent"], c["task"], c["target"]) for c in merged["cells"]]
    assert keys == [(c["agent"], c["task"], c["target"]) for c in grid["cells"]]
    for cell, before in zip(merged["cells"], grid["cells"]):
        replaced = cell["agent"] == "kite" and cell["task"] == "BottlePump"
        assert (cell["episodes"][0]["success"] != before["episodes"][0]["success"]) == replaced


def test_an_arm_and_hand_file_is_evaluated_with_its_import_options_in_the_workers(capsys, tmp_path):
    from kite_envs.embodiments.examples import arm_with_hand_urdf

    robot = arm_with_hand_urdf(tmp_path)
    base = ["--agent", "random", "--task", "KeyboardPress", "--source", "wuji", "--target-file", str(robot),
            "--episodes", "2", "--quiet", "--env-opt", "num_points=64", "--env-opt", "camera_resolution=16"]
    code, out, err = _run_cli(capsys, *base, "--out", str(tmp_path / "plain.json"))
    assert code == 2 and "pass root_link=" in err and "'palm'" in err  # the whole arm is no hand: says what to pass
    code, out, err = _run_cli(capsys, *base, "--root-link", "palm", "--workers", "2", "--out", str(tmp_path / "r.json"))
    assert code == 0, err
    cell = R.read_results(tmp_path / "r.json")["cells"][0]
    assert cell["robot_file"]["options"] == {"root_link": "palm"}
    assert [e["error"] for e in cell["episodes"]] == [None, None]  # the spawned workers imported the palm's sub-tree
    code, out, err = _run_cli(capsys, "--agent", "random", "--task", "KeyboardPress", "--source", "wuji",
                              "--target", "allegro", "--root-link", "palm", "--out", str(tmp_path / "x.json"))
    assert code == 2 and "import options for --target-file" in err
