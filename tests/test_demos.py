"""kite-demos: expert demonstrations written as a Minari dataset."""

from __future__ import annotations

import json
import os

import numpy as np
import pytest

from kite_envs import demos


def test_demos_round_trip(tmp_path, monkeypatch):
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path))
    assert demos.main(["--task", "KeyboardPress", "--embodiment", "gripper", "--episodes", "2",
                       "--num-points", "32", "--data-path", str(tmp_path)]) == 0
    import minari

    dataset = minari.load_dataset("kite/keyboardpress-gripper-expert-v0")
    assert dataset.total_episodes == 2
    assert [m["seed"] for m in dataset.storage.get_episode_metadata([0, 1])] == [0, 1]
    meta = json.loads(dataset.storage.metadata["description"])
    assert meta["env_id"] == "KITE/KeyboardPress-Gripper-v0" and meta["expert_successes"] == 2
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
        names = np.array(meta["link_names"])
        touched = {names[i] for k, links in zip(counts, info["contact_links"]) for i in links[:k]}
        assert touched <= {"left_jaw", "right_jaw"}
        assert bool(info["is_success"][-1]) and episode.terminations[-1]


def test_demo_seeds_stay_out_of_the_evaluation_range(tmp_path):
    from kite_envs.seeds import TRAIN_SEED_END

    with pytest.raises(ValueError, match="evaluation seeds are reserved"):
        demos.record("CubePick", "Gripper", 5, seed_start=TRAIN_SEED_END - 2, data_path=str(tmp_path))
    assert not os.listdir(tmp_path)
