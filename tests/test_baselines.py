"""The baseline zoo: naive joint map, retargeting, simulation refinement, shipped checkpoints."""

import gymnasium as gym
import numpy as np
import pytest

import kite_envs
from kite_agents import checkpoints
from kite_agents.interface import MissingCheckpointError, make_agent
from kite_baselines import bc, joint_bc, physics_retarget, retarget
from kite_envs import embodiments
from kite_envs.experts.postures import cluster_means, hand_postures

EVAL_SEED = 10_000_000


def run_episode(env, agent, seed: int) -> tuple[bool, int, float]:
    """(success, steps, return) of one episode; the actions' digest rides along in the return."""
    obs, _ = env.reset(seed=seed)
    agent.reset(seed)
    total, steps, success = 0.0, 0, False
    while True:
        obs, reward, terminated, truncated, info = env.step(agent.act(obs))
        total, steps = total + float(reward) + 1e-6 * float(obs["qpos"].sum()), steps + 1
        success |= bool(info["is_success"])
        if terminated or truncated:
            return success, steps, total


def test_naive_joint_map_carries_the_wrist_and_hand_joints_by_index():
    gripper, allegro = embodiments.load("Gripper"), embodiments.load("AllegroHand")
    q = np.array([0.05, -0.02, 0.2, 0.1, -0.2, 0.3, 0.04])
    mapped = joint_bc.map_joints(q, gripper, allegro)
    assert mapped.shape == (allegro.num_joints,)
    np.testing.assert_allclose(mapped[:6], q[:6])
    lo, hi = allegro.joint_limits[6]
    assert mapped[6] == pytest.approx(np.clip(0.04, lo, hi))
    np.testing.assert_allclose(mapped[7:], joint_bc.rest(allegro)[7:])  # padded with the rest pose
    back = joint_bc.map_joints(allegro.joint_limits[:, 1], allegro, gripper)  # truncated and clipped
    assert back.shape == (gripper.num_joints,)
    assert gripper.joint_limits[6, 0] <= back[6] <= gripper.joint_limits[6, 1]


def test_correspondence_pairs_thumbs_fingers_and_the_composite_stick():
    wuji, allegro, barrett = (embodiments.load(n) for n in ("WujiHand", "AllegroHand", "BarrettHand"))
    composite, gripper = embodiments.load("Composite"), embodiments.load("Gripper")

    def link(e, cluster):
        return e.body_names[e.template.body_ids[hand_postures(e).clusters[cluster][0]]]

    assert link(wuji, retarget.roles(wuji).thumb) == "finger1_link4"
    assert link(allegro, retarget.roles(allegro).thumb) == "link_15.0"
    assert link(barrett, retarget.roles(barrett).thumb) == "f3_distal"
    corr = retarget.correspondence(wuji, allegro)
    assert link(wuji, corr[retarget.roles(allegro).thumb]) == "finger1_link4"  # thumb <- thumb
    assert [link(wuji, corr[i]) for i in retarget.roles(allegro).fingers] == [
        "finger2_link4", "finger3_link4", "finger4_link4"]  # index, middle, ring in order
    stick = retarget.roles(composite).tools
    assert [link(composite, i) for i in stick] == ["stick"]
    assert retarget.correspondence(wuji, composite)[stick[0]] == retarget.roles(wuji).press
    # A two-jaw source: every target finger follows the jaw that is not the thumb.
    corr = retarget.correspondence(gripper, allegro)
    assert set(corr[list(retarget.roles(allegro).fingers)]) == set(retarget.roles(gripper).fingers)


def _keypoint_error(source, target, source_q, target_q):
    corr = retarget.correspondence(source, target)
    src = cluster_means(source.fk(source_q)[0], hand_postures(source).clusters)[:, corr]
    tgt = cluster_means(target.fk(target_q)[0], hand_postures(target).clusters)
    return np.linalg.norm(src - tgt, axis=-1)


def test_retargeting_puts_target_keypoints_on_the_sources():
    """Same robot: within 2 mm. Wuji -> Allegro on a closing hand: median within
    10 mm (the Allegro's fingers are 1.3x the Wuji's: not every Wuji fingertip is in reach)."""
    wuji, allegro = embodiments.load("WujiHand"), embodiments.load("AllegroHand")
    posture = hand_postures(wuji)
    wrist = np.array([0.02, -0.03, 0.25, 0.3, -0.2, 0.5])
    s = np.linspace(0.0, 1.0, 40)[:, None]  # source joints move <= 0.04 rad per frame
    trajectory = (1 - s) * posture.open + s * posture.closed
    trajectory[:, :6] = wrist
    same, residual = retarget.retarget_trajectory(trajectory, wuji, wuji)
    assert np.max(_keypoint_error(wuji, wuji, trajectory, same)) < 2e-3
    assert np.max(residual) < 2e-3
    cross, _ = retarget.retarget_trajectory(trajectory, wuji, allegro)
    error = _keypoint_error(wuji, allegro, trajectory, cross)
    assert np.median(error) < 0.010, f"median keypoint error {1000 * np.median(error):.1f} mm"
    assert np.all(np.abs(np.diff(cross[1:], axis=0))[:, 6:] < 0.5), "retargeted hand joints jump between frames"


def _expert_episode(task: str, embodiment: str, seed: int):
    env = gym.make(f"KITE/{task}-{embodiment}-v0")
    expert = kite_envs.make_expert(env)
    obs, info = env.reset(seed=seed)
    expert.reset(seed)
    actions, state, done = [], {}, False
    while not done:
        action = expert.act(obs)
        obs, _, terminated, truncated, info = env.step(action)
        actions.append(action)
        for k, v in retarget.task_state(info).items():
            state.setdefault(k, []).append(v)
        done = terminated or truncated
    return np.asarray(actions, np.float64), {k: np.stack(v) for k, v in state.items()}


def test_refinement_in_simulation_succeeds_more_often_than_raw_retargeting():
    """Gripper CubePick demonstrations on the Allegro hand (demonstration seeds 0-7): the
    raw kinematic retargeting fails some (2 of 8 when measured), the sampling refinement
    rescues at least one of them."""
    gripper, allegro = embodiments.load("Gripper"), embodiments.load("AllegroHand")
    env = gym.make("KITE/CubePick-AllegroHand-v0")
    rng = np.random.default_rng(0)
    raw_ok = refined_ok = 0
    for seed in range(8):
        actions, state = _expert_episode("CubePick", "Gripper", seed)
        raw, _ = retarget.retarget_trajectory(actions, gripper, allegro)
        result = physics_retarget.refine(env, seed, raw, state, rng)
        raw_ok += result.raw_success
        refined_ok += result.rollout.success
        assert result.best_score >= result.raw_score
    assert raw_ok < 8 and refined_ok > raw_ok, f"refined {refined_ok}/8 vs raw {raw_ok}/8"


def test_bc_reads_the_flagged_part_and_the_layout_from_the_cloud():
    import torch
    rng = np.random.default_rng(0)
    board = np.c_[rng.uniform(-0.09, 0.09, 200), rng.uniform(-0.03, 0.03, 200), np.zeros(200)]  # long along x
    features = np.zeros((200, 2), np.float32)
    features[:, 0] = 1
    features[:5, 1] = 1  # the next key
    board[:5] = [0.05, 0.01, 0.0]
    points = torch.tensor(board[None], dtype=torch.float32)
    feats = torch.tensor(features[None])
    centre = points.mean(dim=1)
    np.testing.assert_allclose(bc.part_anchor(points, feats, centre)[0].numpy(), [0.05, 0.01, 0.0], atol=1e-6)
    no_flag = feats.clone()
    no_flag[..., 1] = 0
    np.testing.assert_allclose(bc.part_anchor(points, no_flag, centre).numpy(), centre.numpy())
    direction = bc.layout_direction(points, feats, centre)[0].numpy()
    assert direction[0] > 0.7 and abs(direction[1]) < 0.1  # rows along x
    for turn in (np.pi / 2, np.pi):
        rot = torch.tensor([[np.cos(turn), -np.sin(turn), 0], [np.sin(turn), np.cos(turn), 0], [0, 0, 1]],
                           dtype=torch.float32)
        turned = bc.layout_direction(points @ rot.T, feats, centre @ rot.T)[0].numpy()
        expected = [np.cos(2 * turn) * direction[0], np.cos(2 * turn) * direction[1]]
        np.testing.assert_allclose(turned, expected, atol=1e-5)  # a half turn reads the same


def test_flagged_first_subsamples_hold_every_point_of_the_flagged_part():
    """With ``flagged_first`` every subsample (training's and the runner's) holds all the
    flagged key's points, so the part anchor reads the same centroid on every draw; the
    rest are distinct random points. Drawn at random, 256 of 512 hold about half of them."""
    import torch
    from kite_agents.pointnet import pick_points, subsample
    features = np.zeros((512, 2), np.float32)
    features[:, 0] = 1
    features[100:108, 1] = 1  # a key of 8 points, the median on KeyboardPress
    generator = torch.Generator().manual_seed(0)
    batch = torch.from_numpy(np.repeat(features[None], 16, axis=0))
    rows = subsample(batch, bc.TRAIN_POINTS, generator, flagged_first=True)
    assert rows.shape == (16, bc.TRAIN_POINTS)
    for row in rows.numpy():
        assert set(range(100, 108)) <= set(row) and len(set(row)) == bc.TRAIN_POINTS
    rng = np.random.default_rng(0)
    for _ in range(5):
        pick = pick_points(features, bc.TRAIN_POINTS, rng, flagged_first=True)
        assert set(range(100, 108)) <= set(pick) and len(set(pick)) == bc.TRAIN_POINTS
    at_random = [len(set(range(100, 108)) & set(pick_points(features, bc.TRAIN_POINTS, rng, False))) for _ in range(20)]
    assert min(at_random) < 8  # the draw the option replaces misses some of the key


def test_bc_runner_executes_part_of_each_chunk_before_re_planning():
    import torch
    torch.manual_seed(0)
    policy = bc.BCPolicy(num_features=2, num_joints=3, horizon=8).eval()
    rng = np.random.default_rng(0)
    observations = [{"point_cloud": rng.normal(size=(300, 3)).astype(np.float32) * 0.05,
                     "point_features": np.ones((300, 2), np.float32)} for _ in range(7)]
    qpos = [rng.normal(size=3) for _ in range(7)]
    for execute in (1, 3):
        runner = bc.BCRunner(policy, execute_steps=execute)
        queries = []
        original = runner._query
        runner._query = lambda o, q: queries.append(len(queries)) or original(o, q)
        runner.reset(5)
        targets = [runner(o, q) for o, q in zip(observations, qpos)]
        assert len(queries) == -(-7 // execute)  # one query per `execute` steps
        runner.reset(5)
        plan = runner._query(observations[0], qpos[0])  # what the first query planned, with the same draw
        np.testing.assert_allclose(np.array(targets[:execute]), plan[:execute])
    with pytest.raises(ValueError, match="execute_steps must be 1..8"):
        bc.BCRunner(policy, execute_steps=0)


def test_bc_agents_execute_their_tasks_share_of_a_chunk_unless_told():
    env = gym.make("KITE/CubePick-Gripper-v0")
    assert make_agent("joint_bc", env, source="Gripper")._run.execute_steps == bc.EXECUTE_STEPS["CubePick"]
    assert make_agent("joint_bc", env, source="Gripper", execute_steps=1)._run.execute_steps == 1
    assert bc.execute_steps_for("MyTask") == bc.DEFAULT_EXECUTE_STEPS


def test_in_domain_joint_bc_beats_random_on_a_short_run():
    env = gym.make("KITE/CubePick-Gripper-v0")
    results = {}
    for name in ("joint_bc", "random"):
        agent = make_agent(name, env, source="Gripper")
        results[name] = sum(run_episode(env, agent, EVAL_SEED + i)[0] for i in range(6))
    assert results["joint_bc"] > results["random"], results


SHIPPED = [("joint_bc", "CubePick", "Gripper", "AllegroHand"), ("retarget", "CubePick", "Gripper", "BarrettHand"),
           ("physics_retarget", "CubePick", "Gripper", "BarrettHand")]


@pytest.mark.parametrize("name,task,source,target", SHIPPED)
def test_shipped_baselines_load_safely_and_repeat_an_episode(name, task, source, target):
    env = gym.make(f"KITE/{task}-{target}-v0")
    agent = make_agent(name, env, source=source)
    assert agent.checkpoint and not agent.privileged
    first = run_episode(env, agent, EVAL_SEED)
    assert run_episode(env, make_agent(name, env, source=source), EVAL_SEED) == first


def test_shipped_baseline_folder_holds_only_listed_safetensors():
    files = sorted(p.name for p in bc.SHIPPED_DIR.iterdir())
    listed = checkpoints._manifest(bc.SHIPPED_DIR)
    weights = [f for f in files if f != checkpoints.MANIFEST]
    assert weights and all(f.endswith(".safetensors") for f in weights), files  # nothing to unpickle
    assert sorted(listed) == weights
    for f in weights:
        checkpoints.load(bc.SHIPPED_DIR / f)  # digest matches the manifest


def test_missing_baseline_checkpoint_names_the_training_command():
    env = gym.make("KITE/CubePick-ShadowHand-v0")
    with pytest.raises(MissingCheckpointError, match="kite-baselines train retarget --task CubePick --source "
                                                     "Gripper --target ShadowHand"):
        make_agent("retarget", env, source="Gripper")


def test_bc_recipe_options_are_checked_before_training():
    from kite_baselines import cli

    with pytest.raises(SystemExit, match="--qpos-dropout within 0..1"):
        cli.main(["train", "joint_bc", "--task", "KeyboardPress", "--source", "WujiHand", "--qpos-dropout", "2"])
    with pytest.raises(SystemExit):  # argparse: not one of the anchors
        cli.main(["train", "joint_bc", "--task", "KeyboardPress", "--source", "WujiHand", "--anchor", "key"])
    with pytest.raises(SystemExit, match="--action-noise must be >= 0"):
        cli.main(["train", "joint_bc", "--task", "KeyboardPress", "--source", "WujiHand", "--action-noise", "-1"])
    with pytest.raises(SystemExit, match="--action-noise applies to joint_bc's source demonstrations, not to retarget"):
        cli.main(["train", "retarget", "--task", "KeyboardPress", "--source", "WujiHand", "--target", "Gripper",
                  "--action-noise", "0.001"])
