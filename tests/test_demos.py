"""kite-demos: expert demonstrations written as a Minari dataset."""

from __future__ import annotations

import json
import os
import sys

import numpy as np
import pytest

from kite_envs import demos


def test_demos_round_trip(tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path))
    assert demos.main(["--task", "KeyboardPress", "--embodiment", "gripper", "--episodes", "2",
                       "--num-points", "32", "--data-path", str(tmp_path)]) == 0
    import minari

    dataset = minari.load_dataset("kite/keyboardpress-gripper-expert-v1")
    assert dataset.total_episodes == 2
    assert [m["seed"] for m in dataset.storage.get_episode_metadata([0, 1])] == [0, 1]
    meta = json.loads(dataset.storage.metadata["description"])
    assert meta["env_id"] == "KITE/KeyboardPress-Gripper-v0" and meta["expert_successes"] == 2
    names = demos.link_names(dataset)  # the documented way; also a dataset attribute
    assert names == tuple(dataset.storage.metadata["link_names"]) == tuple(meta["link_names"])
    assert "left_jaw" in names and names[0] == "world"
    for episode in dataset.iterate_episodes():
        steps = len(episode.actions)
        assert episode.observations["point_cloud"].shape == (steps + 1, 32, 3)
        assert episode.observations["qpos"].shape == (steps + 1, 7)
        info = episode.infos
        assert info["contact_points"].shape == (steps + 1, demos.MAX_CONTACTS, 3)
        counts = info["contact_count"]
        assert counts.max() > 0  # the jaws touched the key
        for k, links in zip(counts, info["contact_links"]):
            assert np.all(links[:k] >= 0) and np.all(links[k:] == -1)
        touched = {names[i] for k, links in zip(counts, info["contact_links"]) for i in links[:k]}
        assert touched <= {"left_jaw", "right_jaw"}
        assert bool(info["is_success"][-1]) and episode.terminations[-1]
    # the same id again: a clear error before anything is recorded, then --overwrite replaces it
    args = ["--task", "KeyboardPress", "--embodiment", "gripper", "--episodes", "1", "--num-points", "32",
            "--data-path", str(tmp_path)]
    capsys.readouterr()
    assert demos.main(args) == 2
    err = capsys.readouterr().err
    assert "kite/keyboardpress-gripper-expert-v1 already exists" in err and "--overwrite" in err
    assert "Traceback" not in err
    assert demos.main(args + ["--overwrite"]) == 0
    assert minari.load_dataset("kite/keyboardpress-gripper-expert-v1").total_episodes == 1


def test_demo_seeds_stay_out_of_the_evaluation_range(tmp_path):
    from kite_envs.seeds import TRAIN_SEED_END

    with pytest.raises(ValueError, match="evaluation seeds are reserved"):
        demos.record("CubePick", "Gripper", 5, seed_start=TRAIN_SEED_END - 2, data_path=str(tmp_path))
    assert not os.listdir(tmp_path)


def test_cli_refuses_bad_arguments_cleanly(tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path))
    with pytest.raises(SystemExit):
        demos.main(["--task", "CubePick", "--embodiment", "Gripper", "--episodes", "0"])
    assert "--episodes: must be at least 1, got 0" in capsys.readouterr().err
    with pytest.raises(ValueError, match="episodes must be a positive int"):
        demos.record("CubePick", "Gripper", 0, data_path=str(tmp_path))
    assert demos.main(["--task", "CubePick", "--embodiment", "Nohand", "--episodes", "1"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("kite-demos: error: unknown embodiment 'Nohand'; valid names: Gripper") and "Traceback" not in err
    assert demos.main(["--task", "CubePick", "--embodiment", str(tmp_path / "missing.urdf")]) == 2
    assert "no such robot file" in capsys.readouterr().err
    assert not os.listdir(tmp_path)


def test_without_minari_the_error_names_the_install_command(monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "minari", None)  # as if not installed
    assert demos.main(["--task", "CubePick", "--embodiment", "Gripper", "--episodes", "1"]) == 2
    assert 'pip install -e ".[demos]"' in capsys.readouterr().err
    with pytest.raises(ImportError, match=r'pip install -e "\.\[demos\]"'):
        demos.record("CubePick", "Gripper", 1)


def test_help_shows_the_real_lower_case_dataset_id(capsys):
    with pytest.raises(SystemExit):
        demos.main(["--help"])
    text = capsys.readouterr().out
    assert "kite/cubepick-gripper-expert-v1" in text and "--overwrite" in text and "--root-link" in text
    assert demos.dataset_id("CubePick", "Gripper") == "kite/cubepick-gripper-expert-v1"


def test_cli_records_an_imported_robot_file_with_its_options(tmp_path, monkeypatch):
    from kite_envs.embodiments.examples import arm_with_hand_urdf

    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path / "data"))
    path = arm_with_hand_urdf(tmp_path)
    assert demos.main(["--task", "KeyboardPress", "--embodiment", str(path), "--embodiment-name", "DemoArmHand",
                       "--root-link", "palm", "--episodes", "1", "--num-points", "32",
                       "--data-path", str(tmp_path / "data")]) == 0
    import minari

    dataset = minari.load_dataset("kite/keyboardpress-demoarmhand-expert-v1")
    names = demos.link_names(dataset)
    assert "palm" in names and "upper_arm" not in names  # the arm was dropped
    assert dataset.spec.action_space.shape == (9,)


def test_noise_injected_demos_store_the_experts_targets_not_the_executed_ones(tmp_path, monkeypatch):
    """DART-style recording: the hand is pushed off the plan, the labels stay the expert's."""
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path))
    assert demos.dataset_id("BottlePump", "WujiHand", 0.002) == "kite/bottlepump-wujihand-expert-noise2mm-v2"
    clean = demos.record("KeyboardPress", "Gripper", 1, num_points=32, progress=False)
    noisy = demos.record("KeyboardPress", "Gripper", 1, num_points=32, progress=False, action_noise=0.004)
    assert noisy.spec.dataset_id == "kite/keyboardpress-gripper-expert-noise4mm-v1"
    assert json.loads(noisy.storage.metadata["description"])["action_noise"] == 0.004
    a, b = next(clean.iterate_episodes()), next(noisy.iterate_episodes())
    steps = min(len(a.actions), len(b.actions))
    # the expert's plan is fixed at reset: the same targets at every step, whatever the state
    np.testing.assert_allclose(a.actions[:steps], b.actions[:steps])
    drift = np.abs(a.observations["qpos"][1:steps, :3] - b.observations["qpos"][1:steps, :3]).max()
    assert 0.001 < drift < 0.05  # the wrist went off the plan by millimetres, not by nothing or metres
    # the same episode seed gives the same noise
    first = [demos.ActionNoise(0.004, 3)(np.zeros(7, np.float32)) for _ in range(2)]
    np.testing.assert_array_equal(first[0], first[1])
    assert np.all(first[0][6:] == 0) and np.abs(first[0][:3]).max() > 0  # the wrist only
    with pytest.raises(ValueError, match="action_noise must be >= 0"):
        demos.record("KeyboardPress", "Gripper", 1, action_noise=-0.01)
