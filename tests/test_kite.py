"""The KITE agent's parts: canonical contacts, E, decoders, labels, checkpoints, wrappers, agents."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch
from gymnasium.utils.env_checker import check_env

import kite_envs
from kite_agents import checkpoints
from kite_agents.canonical import MAX_PATCHES, canonicalize, shifted
from kite_agents.checkpoints import CheckpointError
from kite_agents.encoder import ContactEncoder
from kite_agents.interface import MissingCheckpointError, make_agent
from kite_agents.labels import (HOLD_PRESS_STANDOFF_MAX, POKE_STANDOFF_MAX, SQUEEZE, STANDOFF_MAX, STANDOFF_RATE,
                               episode_labels)
from kite_agents.refine import (HOLD_REACH, OVER_CLEARANCE, PRESS_FOOTPRINT, assign, covers, finger_chains, over_the_hold,
                                pinching_pairs, realise)
from kite_agents.models import load_decoder, load_encoder
from kite_agents.synthetic import SyntheticIntents
from kite_agents.train_decoders import report
from kite_agents.wrappers import IntentAction, ProprioceptionFree
from kite_envs.embodiments.examples import three_finger_urdf


def _pad_contacts(rng: np.random.Generator, centre: np.ndarray, normal: np.ndarray, count: int) -> tuple:
    """``count`` contact points spread over a 2 cm square pad around ``centre``."""
    tangent = np.cross(normal, [0.0, 0.0, 1.0]) if abs(normal[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    tangent /= np.linalg.norm(tangent)
    other = np.cross(normal, tangent)
    offsets = rng.uniform(-0.01, 0.01, size=(count, 2))
    points = centre + offsets[:, :1] * tangent + offsets[:, 1:] * other
    return points, np.repeat(normal[None], count, axis=0)


def _pinch(rng: np.random.Generator, count: int) -> tuple[np.ndarray, np.ndarray]:
    left = _pad_contacts(rng, np.array([0.025, 0.0, 0.025]), np.array([1.0, 0.0, 0.0]), count)
    right = _pad_contacts(rng, np.array([-0.025, 0.0, 0.025]), np.array([-1.0, 0.0, 0.0]), count)
    return np.concatenate([left[0], right[0]]), np.concatenate([left[1], right[1]])


def test_canonical_patches_ignore_how_many_points_made_the_contact():
    rng = np.random.default_rng(0)
    dense = canonicalize(*_pinch(rng, 40))
    sparse = canonicalize(*_pinch(rng, 3))
    assert dense[:, 7].sum() == sparse[:, 7].sum() == 2  # one patch per pad, whatever the density
    order = lambda p: p[np.argsort(p[:, 0])]  # noqa: E731
    assert np.abs(order(dense[:2])[:, :6] - order(sparse[:2])[:, :6]).max() < 0.01  # centroid within 1 cm, same normal
    assert canonicalize(np.zeros((0, 3)), np.zeros((0, 3)))[:, 7].sum() == 0


def test_encoder_is_permutation_invariant_and_robust_to_cardinality():
    encoder, _readout, _ = load_encoder()
    patches = torch.from_numpy(SyntheticIntents(kite_envs.embodiments.load("AllegroHand"), seed=3).sample(64).patches)
    shuffled = patches[:, torch.randperm(MAX_PATCHES)]
    with torch.no_grad():
        assert torch.allclose(encoder(patches), encoder(shuffled), atol=1e-5)
        rng = np.random.default_rng(1)
        z_dense = encoder(torch.from_numpy(canonicalize(*_pinch(rng, 40)))[None])
        z_sparse = encoder(torch.from_numpy(canonicalize(*_pinch(rng, 3)))[None])
        moved = canonicalize(*_pinch(rng, 40))
        moved[:2, 0] += 0.05  # the same pinch 5 cm away: a different intent
        z_moved = encoder(torch.from_numpy(moved)[None])
    assert (z_dense - z_sparse).norm() < 0.25 * (z_dense - z_moved).norm()


def test_synthetic_targets_move_only_the_joints_of_the_touched_links():
    allegro = kite_envs.embodiments.load("AllegroHand")
    batch = SyntheticIntents(allegro, seed=0).sample(256)
    assert batch.mask[:, :6].all()  # the wrist moves every point
    np.testing.assert_allclose(batch.target[~batch.mask], batch.q_t[~batch.mask])
    np.testing.assert_allclose(batch.target[batch.mask], batch.q_c[batch.mask], atol=1e-6)
    # The chosen patch seeds lie on the robot at q_c: FK reproduces them.
    points, _ = allegro.fk(batch.q_c.astype(np.float64))
    rows, slots = np.nonzero(batch.points >= 0)
    seeds = points[rows, batch.points[rows, slots]]
    assert np.linalg.norm(seeds - batch.patches[rows, slots, :3], axis=-1).max() < 0.02


def test_shipped_decoder_beats_the_identity_map_on_held_out_intents():
    allegro = kite_envs.embodiments.load("AllegroHand")
    encoder, readout, _ = load_encoder()
    decoder = load_decoder(allegro)
    figures = report(allegro, encoder, readout, decoder.decoder, samples=300, refined_samples=20)
    assert figures["decoder"]["median_mm"] < 0.4 * figures["identity"]["median_mm"]
    # (refined: 26 mm against 99 on these samples with the shipped checkpoints; 0.25 held
    # with the previous E, whose R was coarser: see docs/kite.md on the synthetic report)
    assert figures["decoder_refined"]["median_mm"] < 0.3 * figures["identity"]["median_mm"]


def test_labels_squeeze_in_contact_and_stand_off_before_it():
    frames = np.zeros((10, MAX_PATCHES, 8), dtype=np.float32)
    touch = canonicalize(*_pinch(np.random.default_rng(0), 5))
    frames[6:] = touch  # contact from frame 6 on
    labels = episode_labels(frames)
    inward = shifted(touch, -SQUEEZE)
    np.testing.assert_allclose(labels[4], inward, atol=1e-6)  # two frames ahead: already squeezing
    np.testing.assert_allclose(labels[9], inward, atol=1e-6)  # the episode's end: the last contacts
    gap = [abs(labels[t, 0, 0]) - abs(touch[0, 0]) for t in range(5)]  # the pads lie on x = +-2.5 cm
    for t in range(4):  # out of the squeeze, closing in by the same step every frame until contact
        assert gap[t] == pytest.approx(min(STANDOFF_MAX, STANDOFF_RATE * (4 - t)) - SQUEEZE, abs=1e-6)
    assert np.diff(gap) == pytest.approx(-STANDOFF_RATE, abs=1e-6)  # no jump into the contact
    # A press (one patch, nothing opposing it): the same ramp, from up to POKE_STANDOFF_MAX above the key.
    press = np.zeros((30, MAX_PATCHES, 8), dtype=np.float32)
    press[25:, 0] = [0.0, 0.0, 0.03, 0.0, 0.0, 1.0, 0.0, 1.0]
    heights = episode_labels(press)[:23, 0, 2] - 0.03
    expected = [min(POKE_STANDOFF_MAX, STANDOFF_RATE * (23 - t)) - SQUEEZE for t in range(23)]
    np.testing.assert_allclose(heights, expected, atol=1e-6)


def test_checkpoints_refuse_altered_and_unlisted_files(tmp_path, monkeypatch):
    shipped = checkpoints.find(checkpoints.ENCODER_FILE)
    assert shipped is not None and shipped.parent == checkpoints.SHIPPED_DIR
    folder = tmp_path / "checkpoints"
    folder.mkdir()
    shutil.copy(shipped, folder / shipped.name)
    shutil.copy(shipped.parent / checkpoints.MANIFEST, folder / checkpoints.MANIFEST)
    groups, meta, digest = checkpoints.load(folder / shipped.name)
    assert "encoder" in groups and digest == checkpoints.sha256(shipped)
    data = bytearray((folder / shipped.name).read_bytes())
    data[-100] ^= 0xFF
    (folder / shipped.name).write_bytes(bytes(data))
    with pytest.raises(CheckpointError, match="altered"):
        checkpoints.load(folder / shipped.name)
    (folder / "stranger.safetensors").write_bytes(shipped.read_bytes())
    with pytest.raises(CheckpointError, match="not listed"):
        checkpoints.load(folder / "stranger.safetensors")


def test_missing_policy_names_the_training_command(tmp_path, monkeypatch):
    monkeypatch.setenv("KITE_DATA_DIR", str(tmp_path))
    monkeypatch.setattr(checkpoints, "SHIPPED_DIR", tmp_path / "nothing")
    env = gym.make("KITE/CubePick-AllegroHand-v0")
    with pytest.raises(MissingCheckpointError, match="kite-train decoders"):
        make_agent("kite", env, source="Gripper")


def test_every_shipped_policy_loads_against_the_shipped_encoder(monkeypatch, tmp_path):
    # the grid's three and the matrix's (float16) policies: each one's z means what E's does
    from kite_agents.models import load_policy
    monkeypatch.setenv("KITE_DATA_DIR", str(tmp_path))  # the package's files only
    _encoder, _readout, digest = load_encoder()
    shipped = sorted(Path(checkpoints.SHIPPED_DIR).glob("policy-*.safetensors"))
    plain = [p for p in shipped if "finetuned" not in p.name]
    assert {p.name for p in plain} >= {"policy-CubePick-Gripper.safetensors",
                                       "policy-KeyboardPress-WujiHand.safetensors",
                                       "policy-BottlePump-WujiHand.safetensors"}
    for path in plain:
        task, source = path.stem.split("-")[1:3]
        policy, meta, _ = load_policy(task, source, digest)
        assert (meta["task"], meta["source"]) == (task, source)
        assert all(p.dtype == torch.float32 for p in policy.parameters())  # float16 files load as float32


def test_a_pi_trained_on_flagged_first_subsamples_reads_every_flagged_point_at_run_time(monkeypatch, tmp_path):
    """A pi trained with ``--flagged-first`` keeps the rule in its checkpoint, and its loop
    then puts every point of the next key into each 256-point subsample (the shipped
    KeyboardPress pi of the Barrett hand); one trained without draws them at random."""
    from kite_agents.kite import PolicyLoop
    from kite_agents.models import load_policy
    monkeypatch.setenv("KITE_DATA_DIR", str(tmp_path))
    encoder, _readout, digest = load_encoder()
    env = gym.make("KITE/KeyboardPress-BarrettHand-v0")
    obs, _ = env.reset(seed=10_000_000)
    flagged = int((obs["point_features"][:, 0] * obs["point_features"][:, 1] > 0).sum())
    assert 0 < flagged < 64
    seen = {}
    for source in ("BarrettHand", "WujiHand"):
        policy, meta, _ = load_policy("KeyboardPress", source, digest)
        assert policy.flagged_first == bool(meta.get("flagged_first", False)) == (source == "BarrettHand")
        loop = PolicyLoop(policy, encoder)
        counts = []
        original = policy.patches
        monkeypatch.setattr(policy, "patches", lambda p, f, z: counts.append(int((f[0, :, 1] > 0).sum())) or original(p, f, z))
        for seed in range(4):
            loop.reset(seed)
            loop.step(obs)
        seen[source] = counts
    assert seen["BarrettHand"] == [flagged] * 4
    assert min(seen["WujiHand"]) < flagged  # drawn at random, some of the key is left out
    env.close()


def test_shipped_checkpoints_stay_within_20_mb():
    # the budget for what `pip install` carries (decoders, E, every shipped pi)
    total = sum(p.stat().st_size for p in Path(checkpoints.SHIPPED_DIR).glob("*.safetensors"))
    assert 0 < total <= 20 * 1024 * 1024, f"{total / 2**20:.1f} MB of shipped checkpoints"


def test_few_shot_frames_keep_the_source_and_target_episodes_apart():
    """The few-shot fine-tune trains on the source's frames and the target's together
    (``Frames.concat``): episode indices are numbered on, so the held-out split and the
    first-frame labels never join a source episode to a target one."""
    from kite_agents.train_policy import Frames

    def part(episodes: list[int]) -> Frames:
        n = len(episodes)
        return Frames(np.zeros((n, 4, 3), np.float32), np.zeros((n, 4, 1), np.float32),
                      np.zeros((n, MAX_PATCHES, 8), np.float32), np.zeros((n, MAX_PATCHES, 8), np.float32),
                      np.array(episodes))

    both = Frames.concat([part([0, 0, 1, 1, 1]), part([0, 0, 1])])
    assert both.episode.tolist() == [0, 0, 1, 1, 1, 2, 2, 3]
    assert both.labels.shape == (8, MAX_PATCHES, 8)


def test_missing_few_shot_policy_names_its_fine_tuning_command():
    env = gym.make("KITE/BottlePump-AllegroHand-v0")
    with pytest.raises(MissingCheckpointError, match="kite-train policy --task BottlePump --source WujiHand "
                                                     "--target AllegroHand --target-demos 10"):
        make_agent("kite", env, source="WujiHand", target_demos=10)


def test_intent_wrappers_pass_gymnasiums_checker():
    env = ProprioceptionFree(IntentAction(gym.make("KITE/KeyboardPress-BarrettHand-v0")))
    assert "qpos" not in env.observation_space.spaces
    assert env.action_space.shape == (64,)
    check_env(env, skip_render_check=True)
    env.reset(seed=10_000_000)
    with pytest.raises(ValueError, match="expected"):
        env.step(np.zeros(3, dtype=np.float32))
    with pytest.raises(ValueError, match="NaN"):
        env.step(np.full(64, np.nan, dtype=np.float32))


def _episode(agent_name: str, env_id: str, seed: int, steps: int) -> tuple[float, bool]:
    env = gym.make(env_id, reward_type="dense")
    agent = make_agent(agent_name, env)
    obs, _ = env.reset(seed=seed)
    agent.reset(seed)
    total, success = 0.0, False
    for _ in range(steps):
        obs, reward, terminated, truncated, info = env.step(agent.act(obs))
        total += float(reward)
        success |= bool(info["is_success"])
        if terminated or truncated:
            break
    return total, success


def test_kite_with_shipped_checkpoints_beats_random_and_repeats_itself():
    env_id, seed = "KITE/KeyboardPress-AllegroHand-v0", 10_000_000
    kite = _episode("kite", env_id, seed, 40)
    random = _episode("random", env_id, seed, 40)
    assert kite[0] > random[0]
    assert _episode("kite", env_id, seed, 40) == kite  # same seed, same episode


def test_no_latent_ablation_with_shipped_decoders_beats_random_and_repeats_itself():
    env_id, seed = "KITE/CubePick-AllegroHand-v0", 10_000_000
    ablation = _episode("kite-nolatent", env_id, seed, 30)
    assert ablation[0] > _episode("random", env_id, seed, 30)[0]
    assert _episode("kite-nolatent", env_id, seed, 30) == ablation


def test_no_latent_decoders_train_and_are_found_by_the_ablation(tmp_path, monkeypatch):
    from kite_agents import no_latent

    monkeypatch.setenv("KITE_DATA_DIR", str(tmp_path))
    done = subprocess.run([sys.executable, "-m", "kite_agents.train_cli", "decoders", "--no-latent", "--embodiments",
                           "Gripper", "--steps", "20", "--report-samples", "0"], capture_output=True, text=True,
                          timeout=600)
    assert done.returncode == 0, done.stderr[-2000:]
    gripper = kite_envs.embodiments.load("Gripper")
    assert (checkpoints.user_dir() / no_latent.decoder_file(gripper)).exists()
    assert not (checkpoints.user_dir() / checkpoints.ENCODER_FILE).exists()  # E is not retrained or replaced
    q = no_latent.load_decoder(gripper).decode(gripper.clip(np.zeros(gripper.num_joints)), torch.zeros(32))
    assert q.shape == (gripper.num_joints,) and np.all(np.isfinite(q))


def test_new_robot_decoder_trains_from_its_file_and_is_found_again(tmp_path, monkeypatch):
    monkeypatch.setenv("KITE_DATA_DIR", str(tmp_path / "data"))
    urdf = three_finger_urdf(tmp_path)
    done = subprocess.run([sys.executable, "-m", "kite_agents.train_cli", "decoders", "--embodiment-file", str(urdf),
                           "--name", "TestTriHand", "--steps", "30", "--report-samples", "0"],
                          capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-2000:]
    robot = kite_envs.embodiments.load(urdf, name="TestTriHand")
    written = checkpoints.user_dir() / checkpoints.decoder_file(robot)
    assert written.exists()
    decoder = load_decoder(robot)
    q = decoder.decode(robot.clip(np.zeros(robot.num_joints)), torch.zeros(64))
    assert q.shape == (robot.num_joints,) and np.all(np.isfinite(q))
    assert (tmp_path / "data" / "checkpoints" / "decoders-curve.png").exists() or "no plot" in done.stdout


def test_kite_train_refuses_bad_requests_with_reasons(capsys):
    from kite_agents import train_cli

    with pytest.raises(SystemExit, match="at most|1..800"):
        train_cli.main(["policy", "--task", "CubePick", "--source", "Gripper", "--demos", "801"])
    with pytest.raises(SystemExit, match="unknown task"):
        train_cli.main(["policy", "--task", "Juggle", "--source", "Gripper", "--demos", "5"])
    with pytest.raises(SystemExit, match="--occlusion is a share of the clouds, 0..1, got 1.5"):
        train_cli.main(["policy", "--task", "CubePick", "--source", "Gripper", "--occlusion", "1.5"])
    assert train_cli.main(["decoders", "--embodiments", "NoSuchHand", "--steps", "1"]) == 2
    assert "NoSuchHand" in capsys.readouterr().err
    with pytest.raises(SystemExit, match="--root-link, --mount-rpy are import options for --embodiment-file"):
        train_cli.main(["decoders", "--root-link", "palm", "--mount-rpy", "0", "0", "0", "--steps", "1"])


def test_no_latent_ablation_reads_back_its_contacts_and_names_its_training_command(tmp_path, monkeypatch):
    from kite_agents.encoder import sort_patches
    from kite_agents.no_latent import FlatContacts, FlatReadout

    patches = torch.from_numpy(np.stack([canonicalize(*_pinch(np.random.default_rng(s), 5)) for s in range(3)]))
    flat = FlatContacts()(patches)
    assert flat.shape == (3, MAX_PATCHES * 8)
    torch.testing.assert_close(FlatReadout()(flat), sort_patches(patches), atol=1e-6, rtol=0)
    torch.testing.assert_close(FlatContacts()(patches.flip(1)), flat)  # the patches' order does not matter
    monkeypatch.setenv("KITE_DATA_DIR", str(tmp_path))
    monkeypatch.setattr(checkpoints, "SHIPPED_DIR", tmp_path / "nothing")
    env = gym.make("KITE/CubePick-AllegroHand-v0")
    with pytest.raises(MissingCheckpointError, match="kite-train decoders --no-latent --embodiments AllegroHand"):
        make_agent("kite-nolatent", env, source="Gripper")


def test_labels_approach_a_grasp_as_a_grasp_and_let_a_press_up():
    """Touches just before a grasp are part of its approach (the whole grasp is what is
    approached, from the squeeze's standoff), and a pressed part coming back up is
    followed, not pushed."""
    rng = np.random.default_rng(0)
    pinch = canonicalize(*_pinch(rng, 5))
    press = np.array([0.0, 0.0, 0.06, 0.0, 0.0, 1.0, 0.0, 1.0], dtype=np.float32)
    frames = np.zeros((40, MAX_PATCHES, 8), dtype=np.float32)
    frames[10:12, 0] = pinch[0]  # one pad grazes first ...
    frames[15:] = pinch  # ... the pinch comes three frames later ...
    frames[18:, 2] = press  # ... and the press on top of it
    frames[30:, 2, 2] += 0.001 * np.arange(10)  # from frame 30 the pressed part rises under the finger
    labels = episode_labels(frames)
    for t in range(16):  # every frame before the complete grasp approaches it, all three patches
        assert (labels[t, :, 7] > 0.5).sum() == 3, t
        np.testing.assert_allclose(labels[t, 2, 2], 0.06 - SQUEEZE + min(HOLD_PRESS_STANDOFF_MAX, STANDOFF_RATE * (16 - t)),
                                   atol=1e-6)
    np.testing.assert_allclose(labels[20, 2, 2], 0.06 - SQUEEZE, atol=1e-6)  # pressed while held
    np.testing.assert_allclose(labels[32, 2, 2], frames[34, 2, 2] + SQUEEZE, atol=1e-6)  # rising: let up, not pushed
    np.testing.assert_allclose(labels[32, :2], shifted(pinch, -SQUEEZE)[:2], atol=1e-6)  # the hold still squeezes


def test_labels_let_a_press_up_but_with_presses_only_keep_squeezing_a_grasp_that_drifts_out():
    """``let_up="presses"``: a pinch whose contacts drift outward (pads sliding on a cube) is
    still squeezed; "all" lets it out. A press rising under the finger is let up either way."""
    pinch = canonicalize(*_pinch(np.random.default_rng(0), 5))
    frames = np.zeros((20, MAX_PATCHES, 8), dtype=np.float32)
    frames[5:] = pinch
    drift = 0.001 * np.arange(15)[:, None]  # 1 mm a frame out along each pad's normal
    frames[5:, :2, :3] += frames[5:, :2, 3:6] * drift[:, None]
    frames[5:, 2] = [0.0, 0.0, 0.06, 0.0, 0.0, 1.0, 0.0, 1.0]  # a press on top ...
    frames[12:, 2, 2] += 0.001 * np.arange(8)  # ... rising from frame 12
    t = 14  # looks two frames ahead: both pads and the press are moving out
    ahead = frames[t + 2]
    for let_up in ("all", "presses"):
        labels = episode_labels(frames, let_up=let_up)
        np.testing.assert_allclose(labels[t, 2, 2], ahead[2, 2] + SQUEEZE, atol=1e-6)  # the press let up
        pads_out = ((labels[t, :2, :3] - ahead[:2, :3]) * ahead[:2, 3:6]).sum(axis=1)  # along each normal
        expected = SQUEEZE if let_up == "all" else -SQUEEZE
        np.testing.assert_allclose(pads_out, [expected, expected], atol=1e-6)
    # pi's labels follow presses only unless told otherwise (kite-train policy's default)
    np.testing.assert_array_equal(episode_labels(frames), episode_labels(frames, let_up="presses"))
    with pytest.raises(ValueError, match="let_up"):
        episode_labels(frames, let_up="none")


def test_a_grasp_is_approached_as_it_settles_on_the_faces_not_where_fingertips_first_close_on_edges():
    """Fingertips that first close on a cube's top edges (normals tilted 25 degrees down,
    130 apart: already a squeeze) and settle on its faces four frames later: the approach
    aims at the settled pinch, and the edge frames are part of it."""
    settled = canonicalize(*_pinch(np.random.default_rng(0), 5))  # pads on x = +-2.5 cm, normals level
    edges = settled.copy()
    edges[:2, 2] += 0.02  # 2 cm higher, at the top edges ...
    tilt = np.radians(25.0)
    edges[:2, 3:6] = [[np.cos(tilt), 0.0, -np.sin(tilt)], [-np.cos(tilt), 0.0, -np.sin(tilt)]]  # ... from above
    frames = np.zeros((30, MAX_PATCHES, 8), dtype=np.float32)
    frames[10:14] = edges
    frames[14:] = settled
    labels = episode_labels(frames)
    goal = shifted(settled, -SQUEEZE)
    for t in range(12):  # up to two frames before the settled grasp: backed off from it, closing in
        out = ((labels[t, :2, :3] - goal[:2, :3]) * goal[:2, 3:6]).sum(axis=1)
        np.testing.assert_allclose(out, min(STANDOFF_MAX, STANDOFF_RATE * (12 - t)), atol=1e-6)
        np.testing.assert_allclose(labels[t, :2, 3:6], settled[:2, 3:6], atol=1e-6)
    np.testing.assert_allclose(labels[12], goal, atol=1e-6)  # then squeezed where it settles
    # With no settled frame in the window the first of the fullest frames stays the aim.
    frames[14:] = edges
    np.testing.assert_allclose(episode_labels(frames)[9, :2, 3:6], edges[:2, 3:6], atol=1e-6)


def test_a_new_hold_and_press_is_searched_for_and_a_thumb_opposes_a_finger():
    """Both contacts of a new pinch near the one contact before it are a new pinch (not that
    contact moving); for a neck-sized pinch with a press above it, asked of the open
    Allegro hand, the search turns the hand so the thumb opposes a finger (the nearest
    points are two side-by-side fingers, which left one 19 mm off the neck)."""
    previous = np.array([[0.0, 0.0, 0.15]])
    assert covers(previous, previous + 0.005)
    assert not covers(previous, np.array([[0.006, 0.0, 0.15], [-0.006, 0.0, 0.15]]))
    env = gym.make("KITE/BottlePump-AllegroHand-v0", num_points=16, camera_resolution=4)
    emb = env.unwrapped.embodiment
    q0 = env.reset(seed=0)[0]["qpos"].astype(np.float64)
    env.close()
    points, _ = emb.fk(q0[None])
    body = np.asarray(emb.template.body_ids)
    below = points[0, np.asarray(emb.template.distal)].mean(axis=0) - [0.0, 0.0, 0.08]
    patches = np.zeros((MAX_PATCHES, 8), dtype=np.float32)
    patches[0] = [*(below + [0.006, 0.0, 0.0]), 1.0, 0.0, 0.0, 0.0, 1.0]  # a 24 mm neck squeezed 6 mm
    patches[1] = [*(below - [0.006, 0.0, 0.0]), -1.0, 0.0, 0.0, 0.0, 1.0]
    patches[2] = [*(below + [-0.01, 0.0, 0.026]), 0.0, 0.0, 1.0, 0.0, 1.0]  # the pump head's top, 26 mm up
    q, _cost, chosen = realise(emb, q0, patches)
    names = {emb.model.body(int(body[i])).name for i in chosen}
    assert "link_15.0" in names, names  # the thumb's tip
    after, _ = emb.fk(q[None])
    assert np.linalg.norm(after[0, chosen[:2]] - patches[:2, :3], axis=1).max() < 0.015  # 3-5 mm today
    chains = finger_chains(emb)
    thumb = emb.model.body("link_15.0").id
    assert {emb.model.body(int(b)).name for b in chains[thumb]} == {"link_12.0", "link_13.0", "link_14.0", "link_15.0"}


def test_the_composite_holds_with_its_jaws_and_presses_with_its_stick():
    """A neck held under a pump head, approached from 3 cm as the labels ask and closed in
    step by step with the last step's links kept (as the deployed decoder does): the jaws
    pinch (the stick closes into nothing), the stick presses, and no pad reaches far up
    past the asked hold (35 mm pads pinching the neck's top closed on the pump head)."""
    env = gym.make("KITE/BottlePump-Composite-v0", num_points=16, camera_resolution=4)
    emb = env.unwrapped.embodiment
    q = env.reset(seed=0)[0]["qpos"].astype(np.float64)
    env.close()
    body = np.asarray(emb.template.body_ids)
    grasp = np.zeros((MAX_PATCHES, 8), dtype=np.float32)
    grasp[0] = [0.006, 0.0, 0.147, 1.0, 0.0, 0.0, 0.0, 1.0]  # a 24 mm neck, squeezed 6 mm
    grasp[1] = [-0.006, 0.0, 0.147, -1.0, 0.0, 0.0, 0.0, 1.0]
    grasp[2] = [-0.01, 0.0, 0.175, 0.0, 0.0, 1.0, 0.0, 1.0]  # the head's top, 28 mm up
    previous = None
    for standoff in np.arange(HOLD_PRESS_STANDOFF_MAX, -1e-4, -STANDOFF_RATE):
        patches = grasp.copy()
        patches[:3, :3] += patches[:3, 3:6] * standoff
        q, _cost, chosen = realise(emb, q, patches, previous=previous)
        previous = (patches[:3, :3], chosen)
    names = [emb.model.body(int(body[i])).name for i in chosen]
    assert sorted(names[:2]) == ["left_jaw", "right_jaw"] and names[2] == "stick", names
    after, _ = emb.fk(q[None])
    jaws = np.isin(body, body[chosen[:2]])
    assert after[0, jaws, 2].max() < 0.147 + HOLD_REACH + 0.002  # 4.5 mm above the asked hold today
    assert abs(after[0, chosen[2], 2] - 0.175) < 0.012  # the stick over the head's top (7.7 mm above today)


def test_a_press_is_made_by_the_leading_point_of_its_link():
    """The refinement realises a poke with the lowest point of the chosen link along the
    push, wherever the link turns: no other part of that fingertip may reach below the
    asked point (a fingertip tilted onto its side pressed the next row of keys)."""
    for name in ("AllegroHand", "BarrettHand", "WujiHand"):
        env = gym.make(f"KITE/KeyboardPress-{name}-v0", num_points=16, camera_resolution=4)
        emb = env.unwrapped.embodiment
        q0 = env.reset(seed=0)[0]["qpos"].astype(np.float64)  # the start pose, 24 cm above the table
        env.close()
        points, _ = emb.fk(q0[None])
        body = np.asarray(emb.template.body_ids)
        rng = np.random.default_rng(1)
        for _ in range(3):
            seed = rng.choice(np.flatnonzero(np.asarray(emb.template.distal)))
            asked = points[0, seed] + np.array([rng.uniform(-0.03, 0.03), rng.uniform(-0.03, 0.03), -0.04])
            patch = np.zeros((MAX_PATCHES, 8), dtype=np.float32)
            patch[0] = [*asked, 0.0, 0.0, 1.0, 0.0, 1.0]  # press straight down, normal out of the surface: up
            q, _cost, chosen = realise(emb, q0, patch, iters=40)
            after, _ = emb.fk(q[None])
            link = body == body[chosen[0]]
            lowest = after[0, link, 2].min()
            over = link & (np.linalg.norm(after[0, :, :2] - asked[:2], axis=1) < PRESS_FOOTPRINT)
            assert after[0, chosen[0], 2] == pytest.approx(after[0, over, 2].min(), abs=1e-4), name  # touches first
            assert np.linalg.norm(after[0, chosen[0]] - asked) < 0.02, name  # (other links keep clear, so not exact)
            assert lowest > asked[2] - 0.001, f"{name}: its link reaches {1000 * (asked[2] - lowest):.1f} mm below"


@pytest.mark.parametrize("anchored", [True, False])
def test_policy_patches_move_with_the_object(anchored):
    """pi sees the object, not the table: the same cloud moved across the table gives the
    same patches moved by as much (both heads; the anchored one points at cloud points)."""
    from kite_agents.policy import IntentPolicy

    torch.manual_seed(0)
    policy = IntentPolicy(2, anchored=anchored).eval()
    points = torch.rand(1, 64, 3) * 0.05
    features = torch.ones(1, 64, 2)
    features[0, 40:, 0] = 0.0  # padding rows: not part of the object
    z_prev = torch.zeros(1, 64)
    shift = torch.tensor([0.07, -0.04, 0.0])
    with torch.no_grad():
        a = policy.patches(points, features, z_prev)
        b = policy.patches(points + shift, features, z_prev)
    torch.testing.assert_close(b[..., :3], a[..., :3] + shift, atol=1e-5, rtol=0)
    torch.testing.assert_close(b[..., 3:], a[..., 3:], atol=1e-5, rtol=0)
    if anchored:  # anchors lie among the object's points, not the padding
        moved = points.clone()
        moved[0, 40:] += 5.0
        with torch.no_grad():
            c = policy.patches(moved, features, z_prev)
        torch.testing.assert_close(c, a, atol=1e-5, rtol=0)


def _allegro_at_its_start_pose() -> tuple:
    """The Allegro hand's embodiment and start configuration (KeyboardPress, seed 0), E and its deployed decoder."""
    env = gym.make("KITE/KeyboardPress-AllegroHand-v0", num_points=16, camera_resolution=4)
    emb = env.unwrapped.embodiment
    q = env.reset(seed=0)[0]["qpos"].astype(np.float64)
    env.close()
    encoder, _readout, _digest = load_encoder()
    return emb, q, encoder, load_decoder(emb)


def test_a_press_lets_up_then_comes_down_on_the_next_key_from_above():
    """The deployed decoder, asked for a press 4 cm across from the one its link is making,
    first lifts that link out of the pressed spot, then brings it over the new one from
    above: no part of the robot drops below the keys' level on the way (moved across at
    once, a fingertip still in a key dragged onto its neighbour and pressed it). Asked for
    the same press again, it stays down."""
    emb, q, encoder, decoder = _allegro_at_its_start_pose()

    def press_at(point: np.ndarray) -> torch.Tensor:
        patch = np.zeros((1, MAX_PATCHES, 8), dtype=np.float32)
        patch[0, 0] = [*point, 0.0, 0.0, 1.0, 0.0, 1.0]  # press straight down
        with torch.no_grad():
            return encoder(torch.from_numpy(patch))[0]

    def lowest(q: np.ndarray) -> np.ndarray:
        points, _ = emb.fk(q[None])
        return points[0][int(np.argmin(points[0, :, 2]))]

    a = lowest(q) + np.array([0.0, 0.0, -0.04])
    b = a + np.array([0.04, 0.0, 0.0])
    for _ in range(6):  # the robot is taken to reach each step's target (kinematics only)
        q = decoder.decode(q, press_at(a))
    assert np.linalg.norm(lowest(q) - a) < 0.012  # pressing at a
    held = decoder.decode(q, press_at(a))
    assert abs(lowest(held)[2] - lowest(q)[2]) < 0.003  # the same press again: it stays down
    q = held
    first = decoder.decode(q, press_at(b))
    assert lowest(first)[2] > lowest(q)[2] + 0.006  # lifted first ...
    assert abs(lowest(first)[0] - lowest(q)[0]) < 0.01  # ... not moved across
    q, path = first, []
    for _ in range(12):
        q = decoder.decode(q, press_at(b))
        path.append(lowest(q))
    path = np.array(path)
    between = np.abs(path[:, 0] - b[0]) > 0.012  # not yet over b
    assert (path[between, 2] > a[2] + 0.006).all(), path  # over the keys between: kept up
    assert np.linalg.norm(path[-1] - b) < 0.012  # and then pressing at b


def test_last_step_names_the_asked_press_and_the_template_point_that_makes_it():
    """``IntentDecoder.last_step`` (what diagnostics such as ``cubepick_phases.py --trace``
    read): empty before the first step and after a reset; after a step, the patch pi's
    intent asked (read back to within a few mm) and the template point the refinement put
    on it, which lies on the asked press in the commanded configuration."""
    emb, q, encoder, decoder = _allegro_at_its_start_pose()
    asked, points = decoder.last_step
    assert asked.shape == (0, 8) and points.shape == (0,)
    points_now, _ = emb.fk(q[None])
    target = points_now[0][int(np.argmin(points_now[0, :, 2]))] + np.array([0.0, 0.0, -0.03])
    patch = np.zeros((1, MAX_PATCHES, 8), dtype=np.float32)
    patch[0, 0] = [*target, 0.0, 0.0, 1.0, 0.0, 1.0]
    with torch.no_grad():
        z = encoder(torch.from_numpy(patch))[0]
    for _ in range(6):
        q = decoder.decode(q, z)
    asked, points = decoder.last_step
    assert len(asked) == 1 and np.linalg.norm(asked[0, :3] - target) < 0.005
    assert len(points) == 1
    commanded, _ = emb.fk(q[None])
    assert np.linalg.norm(commanded[0][points[0]] - target) < 0.012
    decoder.reset()
    assert len(decoder.last_step[0]) == 0 and len(decoder.last_step[1]) == 0


def test_kite_waits_for_a_hand_on_its_way_but_not_for_a_stopped_one():
    """pi is not stepped while the hand is still closing in on the decoder's command (the
    decoder gets the same latent again); a hand at its command, or one that has stopped
    short of it (held by contact), lets pi move on."""
    env = gym.make("KITE/CubePick-BarrettHand-v0")
    obs, _ = env.reset(seed=10_000_000)

    def started() -> tuple:
        agent = make_agent("kite", env, source="Gripper")
        agent.reset(10_000_000)
        agent.act(obs)  # from 24 cm up, pi's first latent asks for a grasp far below
        return agent, agent.loop.z.clone(), agent.decoder.last_command.copy()

    def at(q: np.ndarray) -> dict:
        return dict(obs, qpos=q.astype(obs["qpos"].dtype))

    agent, z1, command = started()
    halfway = obs["qpos"] + 0.5 * (command - obs["qpos"])
    assert agent.pacing.gap_mm(halfway) > 40.0
    agent.act(at(halfway))
    assert torch.equal(agent.loop.z, z1)  # on its way: pi waits
    agent.act(at(halfway))
    assert not torch.equal(agent.loop.z, z1)  # no nearer than a step ago: pi moves on

    agent, z1, command = started()
    agent.act(at(command))
    assert not torch.equal(agent.loop.z, z1)  # there: pi moves on


def test_the_oracle_refuses_an_unknown_let_up_rule_by_name():
    env = gym.make("KITE/CubePick-Gripper-v0", num_points=16, camera_resolution=4)
    with pytest.raises(ValueError, match="let_up must be one of all, presses"):
        make_agent("oracle", env, let_up="squeezes")
    env.close()


def test_the_oracle_replay_waits_for_the_target_at_each_stage():
    """The oracle replays the source expert's frames one per step, but holds the last frame
    of a stage (KeyboardPress: up to the next key's press) until the target has completed
    as many stages, and skips ahead when the target is ahead; the source's stages are its
    keys pressed."""
    from kite_agents.oracle import replay_frame

    stages = np.array([0, 0, 0, 1, 1, 2, 2, 3])
    frame, frames = -1, []
    for target_stage in (0, 0, 0, 0, 0, 1, 1, 1, 2, 2, 2, 3, 3):
        frame = replay_frame(stages, frame, target_stage)
        frames.append(frame)
    assert frames == [0, 1, 2, 2, 2, 3, 4, 4, 5, 6, 6, 7, 7]
    assert replay_frame(stages, 1, 2) == 5  # a target ahead skips to its stage
    assert replay_frame(stages, 7, 3) == 7  # the last frame stays

    env = gym.make("KITE/KeyboardPress-AllegroHand-v0", num_points=16, camera_resolution=4)
    agent = make_agent("oracle", env, source="WujiHand")
    labels, source = agent.source_episode(10_000_000)
    assert len(labels) == len(source)
    assert source[0] == 0 and source[-1] == 3 and (np.diff(source) >= 0).all()
    assert set(np.diff(source)) <= {0, 1}  # one key at a time

    # BottlePump's stages: the head pressed while held, then let up (the stroke done).
    env = gym.make("KITE/BottlePump-Composite-v0", num_points=16, camera_resolution=4)
    agent = make_agent("oracle", env, source="WujiHand")
    labels, source = agent.source_episode(10_000_000)
    assert source[0] == 0 and source[-1] == 2
    pressed = np.flatnonzero(source == 1)
    assert len(pressed) and (source[:pressed[0]] == 0).all() and (source[pressed[-1] + 1:] == 2).all()


def test_a_new_press_goes_to_the_link_that_realises_it_best():
    """A press with no link yet (the episode's first key) is given to the distal link whose
    short solve realises it with the least residual and change, not to the one that happens
    to lead at the start pose: the Composite presses with its stick (pressing with a jaw
    tilted down, its housing came down on the keys and held the jaw 5 mm above its key)."""
    env = gym.make("KITE/KeyboardPress-Composite-v0", num_points=16, camera_resolution=4)
    base = env.unwrapped
    body = np.asarray(base.embodiment.template.body_ids)
    stick = base.embodiment.model.body("stick").id
    for seed in range(6):
        obs, info = env.reset(seed=seed)
        key_top = base.data.xpos[base.task._keys[info["target_keys"][0]]] + np.array([0.0, 0.0, 0.004])
        patch = np.zeros((MAX_PATCHES, 8), dtype=np.float32)
        patch[0] = [*(key_top - [0.0, 0.0, 0.006]), 0.0, 0.0, 1.0, 0.0, 1.0]  # press the first key
        _q, _cost, chosen = realise(base.embodiment, obs["qpos"].astype(np.float64), patch)
        assert body[chosen[0]] == stick, f"seed {seed}"
    env.close()


def test_a_pinch_is_made_by_links_that_close_toward_each_other():
    """A pinch's pair is chosen among the links that come together under the hand's grasp
    synergy: the thumb against a finger, the Barrett hand's opposed finger against the
    other two, jaw against jaw; never two fingers side by side (chosen from the start pose,
    they pinched the cube spread apart and let it slip), nor the Composite's stick."""
    def names(robot):
        embodiment = kite_envs.embodiments.load(robot)
        pairs = pinching_pairs(embodiment)
        assert all((b, a) in pairs for a, b in pairs)  # either order
        return {tuple(sorted(embodiment.body_names[i].split("/")[-1] for i in pair)) for pair in pairs}

    assert names("AllegroHand") == {("link_15.0", "link_3.0"), ("link_15.0", "link_7.0"), ("link_11.0", "link_15.0")}
    assert names("BarrettHand") == {("f1_distal", "f3_distal"), ("f2_distal", "f3_distal")}
    assert names("Composite") == names("Gripper") == {("left_jaw", "right_jaw")}
    assert all("finger1_link4" in pair for pair in names("WujiHand"))  # the thumb
    assert all("thdistal" in pair for pair in names("ShadowHand"))


def test_a_new_pinch_from_the_start_pose_goes_to_the_thumb():
    """From the start pose 24 cm above the table, a pinch asked on two opposite faces of
    the cube is given to the thumb and a finger (the least-change pair among all was two
    fingers side by side on these seeds)."""
    env = gym.make("KITE/CubePick-AllegroHand-v0", num_points=16, camera_resolution=4)
    base = env.unwrapped
    body = np.asarray(base.embodiment.template.body_ids)
    thumb = base.embodiment.model.body("link_15.0").id
    for seed in range(3):
        obs, info = env.reset(seed=seed)
        cube = base.task.expert_goals(base.model, base.data)[0]  # its centre and yaw
        centre = cube.centre
        normal = np.array([np.cos(cube.yaw), np.sin(cube.yaw), 0.0])  # out of one face
        patches = np.zeros((MAX_PATCHES, 8), dtype=np.float32)
        patches[0] = [*(centre + 0.019 * normal), *normal, 0.0, 1.0]  # 6 mm into each face
        patches[1] = [*(centre - 0.019 * normal), *(-normal), 0.0, 1.0]
        _q, _cost, chosen = realise(base.embodiment, obs["qpos"].astype(np.float64), patches)
        assert thumb in body[chosen], f"seed {seed}: {body[chosen]}"
    env.close()


def test_a_press_goes_to_a_free_fingertip_or_stick_before_the_palm():
    """A press (a patch with no opposing partner) is given to a distal link while one is
    free, even when a palm point lies nearer than a fingertip's penalty for being proximal
    (the Composite's palm, nearest its pump head for a step, sat on the head for the rest of
    the episode); a squeeze still takes the nearest link."""
    points = np.array([[0.0, 0.0, 0.0], [0.04, 0.0, 0.0], [0.0, 0.0, 0.1], [0.0, 0.05, 0.1]])
    normals = np.tile([0.0, 0.0, -1.0], (4, 1))
    body = np.array([1, 2, 3, 4])  # 1: palm (proximal), 2-4: fingertips
    distal = np.array([False, True, True, True])
    press = np.zeros((MAX_PATCHES, 8))
    press[0] = [0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 1.0]
    assert body[assign(points, normals, body, press, distal=distal)[0]] == 2
    assert body[assign(points, normals, body, press)[0]] == 1  # no distal mask given: nearest
    squeeze = press.copy()
    squeeze[1] = [0.0, 0.0, 0.1, 0.0, 0.0, -1.0, 0.0, 1.0]  # an opposing pair
    assert body[assign(points, normals, body, squeeze, distal=distal)[0]] == 1


def composite_at_a_bottle() -> tuple:
    """The Composite at BottlePump's start pose (seed 0) and a hold-and-press on a bottle at
    the origin: its 24 mm neck pinched (squeezed 6 mm) and its pump head's top pressed."""
    env = gym.make("KITE/BottlePump-Composite-v0", num_points=16, camera_resolution=4)
    emb = env.unwrapped.embodiment
    q0 = env.reset(seed=0)[0]["qpos"].astype(np.float64)
    env.close()
    grasp = np.zeros((MAX_PATCHES, 8), dtype=np.float32)
    grasp[0] = [0.006, 0.0, 0.147, 1.0, 0.0, 0.0, 0.0, 1.0]
    grasp[1] = [-0.006, 0.0, 0.147, -1.0, 0.0, 0.0, 0.0, 1.0]
    grasp[2] = [-0.01, 0.0, 0.175, 0.0, 0.0, 1.0, 0.0, 1.0]
    return emb, q0, grasp


def test_a_jaw_on_the_far_side_of_a_hold_goes_over_the_object():
    """A holding link whose way to its patch crosses the pinch (the Composite's near jaw,
    sent from the start pose to the far side of a bottle's neck, came down through the
    pump head) is asked over the press first: the hold-and-press is raised until the
    link's lowest point clears the press; at the grasp, and for a pinch without a press,
    nothing is raised."""
    emb, q0, grasp = composite_at_a_bottle()
    q, _cost, links = realise(emb, q0, grasp)
    assert over_the_hold(emb, q, grasp, links) == 0.0
    body = np.asarray(emb.template.body_ids)
    across = q.copy()
    across[0] -= 0.08  # the wrist 8 cm toward -x: the jaw that holds the +x side is now on the -x side
    points = emb.fk(across[None])[0][0]
    assert points[body == body[links[0]]].mean(axis=0)[0] < 0.0
    lift = over_the_hold(emb, across, grasp, links)
    hang = points[links[0], 2] - points[body == body[links[0]], 2].min()  # the jaw below its contact point
    assert lift == pytest.approx(grasp[2, 2] + OVER_CLEARANCE - (grasp[0, 2] - hang), abs=0.01)
    assert lift > 0.03
    pinch = grasp.copy()
    pinch[2] = 0.0  # a pinch alone (CubePick): its approach is the pinch's own business
    assert over_the_hold(emb, across, pinch, links[:2]) == 0.0


def test_a_hold_and_press_keeps_the_grasp_it_searched_for_while_the_hand_gets_there():
    """The deployed decoder searches a new hold-and-press once, then moves on from the
    configuration it asked for: a fifth of the way there (the servos lag), solving afresh
    from where the hand is falls back to a nearer pose that realises the grasp 3-5 cm off
    (the Composite unrolled, its stick away from the pump head), while the decoder's answer
    stays the searched grasp."""
    emb, q0, grasp = composite_at_a_bottle()
    grasp[:3, :3] += grasp[:3, 3:6] * HOLD_PRESS_STANDOFF_MAX  # approached from 3 cm, as the labels ask
    decoder = load_decoder(emb)
    decoder.readout = lambda z: torch.from_numpy(grasp)[None]  # the intent these patches
    z = torch.zeros(64)
    decoder.reset()
    searched = decoder.decode(q0, z)
    previous = decoder._previous

    def error(q: np.ndarray, links: np.ndarray) -> float:
        return float(np.linalg.norm(emb.fk(q[None])[0][0, links] - grasp[:3, :3], axis=1).max())

    assert error(searched, previous[1]) < 0.01  # 5 mm today
    on_the_way = q0 + 0.2 * (searched - q0)
    fresh, _cost, links = realise(emb, on_the_way, grasp, previous=previous, pair_search=False)
    assert error(fresh, links) > 0.03  # 49 mm today
    kept = decoder.decode(on_the_way, z)
    # On the way a jaw may still have to go round the neck: then the whole set is asked
    # higher (over_the_hold), the same grasp shifted up.
    routed = decoder._previous[0]
    lift = routed[:, 2] - grasp[:3, 2]
    assert np.allclose(routed[:, :2], grasp[:3, :2]) and np.allclose(lift, lift[0])
    assert float(np.linalg.norm(emb.fk(kept[None])[0][0, decoder._previous[1]] - routed, axis=1).max()) < 0.015
