"""Third-party robot files, as they ship in a well-kept PyPI package: pybullet's
``pybullet_data`` (``pip install -e ".[robots]"``; the ``test`` extra installs it).

- ``franka_panda/panda.urdf``: an arm + hand file (``root_link="panda_hand"``), bare
  ``package://meshes/...`` paths, jaws closed at zero, placeholder inertias;
- ``xarm/xarm6_with_gripper.urdf``: ROS ``package://xarm_gripper/meshes/...`` paths with
  the package folders beside the file, an arm + gripper (``root_link``), a mimic linkage;
- ``pr2_gripper.urdf``: fingers along the root link's +x, jaws closed at zero,
  placeholder inertias.

Nothing is downloaded: the files are read from the installed package.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import kite_envs
from kite_envs import embodiments
from kite_envs.bench.fk import reference_fk
from kite_envs.embodiments import RobotFileError
from kite_envs.embodiments.analysis import closing_signs, moving_sides, open_pose
from kite_envs.embodiments import examples
from kite_envs.embodiments.examples import pybullet_data_dir

DATA = pybullet_data_dir()  # (found without importing pybullet itself)
pytestmark = pytest.mark.skipif(DATA is None, reason='needs the robot files of pybullet: pip install -e ".[robots]"')

#: The corpus: file, import options, hand joints, open pose of the hand joints, detected finger axis.
CORPUS = {
    "PandaHand": ("franka_panda/panda.urdf", {"root_link": "panda_hand", "inertia_from_geometry": True},
                  ("panda_finger_joint1",), [0.04], (0, 0, 1)),
    "XarmGripper": ("xarm/xarm6_with_gripper.urdf", {"root_link": "xarm_gripper_base_link"},
                    ("drive_joint",), [0.0], (0, 0, 1)),
    "Pr2Gripper": ("pr2_gripper.urdf", {"inertia_from_geometry": True},
                   ("left_gripper_joint", "right_gripper_joint"), [0.548, 0.548], (1, 0, 0)),
}


@pytest.fixture(scope="module")
def corpus():
    return {name: kite_envs.register_embodiment(DATA / file, name=name, **options)
            for name, (file, options, *_rest) in CORPUS.items()}


@pytest.mark.parametrize("name", list(CORPUS))
def test_corpus_robot_imports_with_the_right_mount_and_open_pose(corpus, name):
    file, options, joints, opened, axis = CORPUS[name]
    robot = corpus[name]
    assert robot.hand_joint_names == joints and robot.robot_options == options
    assert robot.mount.how == "detected" and robot.mount.finger_axis == pytest.approx(axis)
    np.testing.assert_allclose(open_pose(robot)[6:], opened)
    # meshes were found (package:// or relative) and sampled
    assert robot.model.nmesh > 0 and len(robot.template) > 200
    # fingers point down: at zero wrist rotation every distal point lies below the wrist
    q = open_pose(robot)[None]
    points = robot.fk(q)[0][0]
    assert (points[robot.template.distal, 2] < -0.02).all()
    # FK stays exact for the imported model
    qs = robot.sample_q(np.random.default_rng(0), 50)
    assert np.abs(robot.fk(qs)[0] - reference_fk(robot, qs)[0]).max() <= 1e-6


def test_closed_at_zero_jaws_close_with_decreasing_joint(corpus):
    for name in ("PandaHand", "Pr2Gripper"):
        assert (closing_signs(corpus[name])[6:] == -1).all(), name
    assert closing_signs(corpus["XarmGripper"])[6] == 1  # its drive joint counts closing travel


def test_a_jaw_gripper_with_linkage_bars_moves_as_two_parts_and_is_refused_the_pump(corpus):
    # The xArm gripper's 4-bar linkage makes its inner knuckles leaves of the tree too (four
    # distal links), but they move with their jaws: two parts, so no hold-and-press.
    xarm = corpus["XarmGripper"]
    assert len(np.unique(xarm.template.body_ids[xarm.template.distal])) == 4
    assert moving_sides(xarm) == 2
    assert [moving_sides(corpus[name]) for name in ("PandaHand", "Pr2Gripper")] == [2, 2]
    assert "KITE/BottlePump-XarmGripper-v0" not in kite_envs.env_ids()
    assert "KITE/KeyboardPress-XarmGripper-v0" in kite_envs.env_ids()
    with pytest.raises(gym.error.NameNotFound, match="at least 3 separately moving parts.*XarmGripper has 2"):
        gym.make("KITE/BottlePump-XarmGripper-v0")


def test_panda_file_needs_root_link_and_inertia_option():
    path = DATA / "franka_panda" / "panda.urdf"
    with pytest.raises(RobotFileError, match=r"reaches 1\.\d+ m from the wrist.*first branches at 'panda_hand'"):
        embodiments.load(path)
    with pytest.raises(RobotFileError, match=r"link 'panda_leftfinger' has mass 0.1 kg and inertia 0.1 kg m\^2.*"
                                             r"inertia_from_geometry=True"):
        embodiments.load(path, root_link="panda_hand")
    hand = embodiments.load(path, root_link="panda_hand", inertia_from_geometry=True)
    assert not any(name.startswith("panda_link") for name in hand.body_names)


@pytest.mark.parametrize("name", list(CORPUS))
def test_corpus_robot_starts_clear_of_the_table(corpus, name):
    env = gym.make(f"KITE/CubePick-{name}-v0", num_points=64)
    obs, info = env.reset(seed=0)
    assert len(info["contact_links"]) == 0  # nothing touches the cube
    lowest = corpus[name].fk(env.unwrapped.home[None])[0][0, :, 2].min()
    assert lowest > 0.05  # nor goes through the table (home clearance 0.24 m where the wrist range allows)
    obs, *_ = env.step(env.unwrapped.home)
    assert np.isfinite(obs["qpos"]).all()
    env.close()


def test_the_docs_corpus_lists_these_files_with_these_options(tmp_path):
    listed = examples.corpus(tmp_path)
    for name, (file, options, *_rest) in CORPUS.items():
        assert listed[name] == (DATA / file, options)
    assert {"TwoJawClosed", "TriMinusZ", "ArmHand"} <= set(listed)


def test_the_pr2_press_keeps_its_pad_corners_off_the_neighbouring_keys(corpus):
    # The PR2's fingertip pads are flat boxes; their surface samples stop short of the
    # edges, so the template's pressing face looked narrower than the box is: a corner
    # reached 11.3 mm from the face's centre, where a neighbouring key cap begins 11.55 mm
    # out (19.05 mm pitch, 7.5 mm half cap), and pressed it (4 of seeds 0-9 failed so).
    from kite_envs.experts import postures
    from kite_envs.experts.press import CLEAR_MARGIN
    from kite_envs.tasks.keyboard_press import CAP_HALF, TRAVEL

    robot, radius, depth = corpus["Pr2Gripper"], CAP_HALF[0] + CLEAR_MARGIN, TRAVEL + 0.001
    q, face, _ = postures._press_search(robot, radius)  # the template alone
    assert postures.corner_clearance(robot, q, face, radius)[0] < 0.0
    posture = postures.press_posture(robot, radius, depth)
    clearance, reach = postures.corner_clearance(robot, posture.q, posture.face, radius)
    assert clearance >= depth and reach <= radius
    env = gym.make("KITE/KeyboardPress-Pr2Gripper-v0", num_points=64)
    expert = kite_envs.make_expert(env)
    for seed in range(4):  # seed 1 pressed a neighbour before
        obs, info = env.reset(seed=seed)
        expert.reset()
        done = False
        while not done:
            obs, _, terminated, truncated, info = env.step(expert.act(obs))
            done = terminated or truncated
        assert info["is_success"], (seed, info.get("failure_reason"))
    env.close()
