"""kite-bench's contract: the JSON layout users and scripts read, and references that
measure what they say. (No timing is asserted: speeds are the benchmark's output.)"""

from __future__ import annotations

import json
import sys

import gymnasium as gym
import mujoco
import numpy as np
import pytest

from kite_envs.bench import cli, envs, vector

ENV_IDS = ["KITE/CubePick-Gripper-v0", "KITE/KeyboardPress-Gripper-v0"]


def test_json_has_per_env_speeds_and_reference(tmp_path, monkeypatch):
    # the full section measures all 15 ids; two are enough to check the layout
    monkeypatch.setitem(cli.SECTIONS, "envs",
                        (lambda quick: {i: envs.measure(i, episodes=1) for i in ENV_IDS}, envs.format_table))
    out = tmp_path / "out.json"
    assert cli.main(["envs", "--quick", "--json", str(out)]) == 0
    result = json.loads(out.read_text())
    assert result["quick"] is True and result["machine"]["python"]
    assert sorted(result["envs"]) == sorted(ENV_IDS)
    for figures in result["envs"].values():
        assert figures["env_steps_per_s"] > 0 and figures["raw_physics_steps_per_s"] > 0
        # the sensor casts fewer rays than it has pixels, and the object hits are a subset of those
        assert 0 < figures["object_hits_per_step"] <= figures["rays_cast_per_step"] < figures["rays_per_step"]


def test_unknown_section_lists_the_valid_ones(capsys):
    with pytest.raises(SystemExit):
        cli.main(["physics"])
    err = capsys.readouterr().err
    assert "invalid choice: 'physics'" in err and "envs" in err and "vector" in err


def test_physics_only_reference_steps_exactly_our_scene():
    """The vector section's bare-physics reference runs the env's own compiled scene from
    its reset state: the same targets give the same states as mj_step on that model."""
    reference = vector.PhysicsOnlyEnv("KITE/CubePick-Gripper-v0")
    env = gym.make("KITE/CubePick-Gripper-v0")
    env.reset(seed=0)
    u = env.unwrapped
    data = mujoco.MjData(u.model)
    spec = mujoco.mjtState.mjSTATE_INTEGRATION
    state = np.empty(mujoco.mj_stateSize(u.model, spec))
    mujoco.mj_getState(u.model, u.data, state, spec)
    mujoco.mj_setState(u.model, data, state, spec)
    reference.reset()
    target = u.home + 0.02
    for _ in range(3):
        reference.step(target)
        data.ctrl[: len(target)] = target
        mujoco.mj_step(u.model, data, nstep=u.substeps)
    np.testing.assert_array_equal(reference._data.qpos, data.qpos)
    assert not np.array_equal(data.qpos, state[1:1 + u.model.nq])  # the targets moved the robot
    reference.reset()
    np.testing.assert_array_equal(reference._data.qpos, state[1:1 + u.model.nq])  # reset restores the start


def test_lockstep_timeline_splits_each_vector_step():
    """The timeline of a lock-step vector step: every part is a real interval inside the
    whole step, and the whole step spans the later worker's start to the results."""
    steps = 30
    rows = vector._lockstep_timeline(lambda: gym.wrappers.TimeLimit(vector.StandInEnv(50, 3), 10), steps)
    assert 0.8 * steps < len(rows) <= steps  # only the steps that reset a finished sub-env are left out
    send, to_start, step, tail, whole = rows.T
    assert (rows >= 0).all()
    assert (whole >= np.maximum.reduce([send, to_start, step, tail])).all()
    np.testing.assert_array_less(to_start + tail, whole)  # the later start and the later end bracket work


def test_scaling_plot_is_written_or_skipped_with_the_reason(tmp_path, monkeypatch):
    from kite_envs.bench import scaling

    out = {"num_points": [{"num_points": 64, "ms_per_step": 1.0, "cloud_ms": 0.3}],
           "num_cameras": [{"num_cameras": 1, "ms_per_step": 1.0, "cloud_ms": 0.2}],
           "dof": [{"embodiment": "Gripper", "dof": 7, "ms_per_step": 0.7, "cloud_ms": 0.2}]}
    path = tmp_path / "scaling.png"
    assert scaling.write_plot(out, str(path), 5) == str(path)
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    monkeypatch.setitem(sys.modules, "matplotlib", None)  # as if not installed
    assert "needs matplotlib" in scaling.write_plot(out, str(tmp_path / "other.png"), 5)
    assert not (tmp_path / "other.png").exists()
