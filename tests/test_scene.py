"""Scenes: the shipped TOML files, validation errors, Cartesian goals, the random generator."""

import math

import numpy as np
import pytest

import ur5jax
from ur5jax import scene as scenes
from ur5jax.scene import SceneError, load_scene, make_scene, random_scene


def task(**extra):
    return {**scenes.THESIS_TASK, "obstacles": [{"name": "ball", "spheres": [[-0.3, -0.6, 0.05, 0.1]]}], **extra}


@pytest.mark.parametrize("name", ["thesis", "shelf", "narrow_gap"])
def test_shipped_scenes_load_and_block_the_straight_line(robot64, name):
    scene = load_scene(robot64, name)
    assert scene.name == name and scene.n_spheres >= 3
    line = np.linspace(0, 1, 101)[:, None] * (np.asarray(scene.q_goal) - np.asarray(scene.q_start)) + np.asarray(scene.q_start)
    clearance, floor = (np.asarray(v) for v in scenes.state_clearance(robot64, scene, line))
    assert clearance[0] > 0 and clearance[-1] > 0 and floor[0] == 0 and floor[-1] == 0
    assert (clearance < 0).any()  # the straight joint-space line collides: a detour is needed


def test_cartesian_goal_is_resolved_by_ik_and_weighted_choice(robot64):
    scene = load_scene(robot64, "shelf")
    pose = np.asarray(ur5jax.forward_kinematics(robot64, scene.q_goal))
    np.testing.assert_allclose(pose[:3, 3], [0.55, 0.0, 0.35], atol=1e-9)
    np.testing.assert_allclose(pose[:3, 2], [1.0, 0.0, 0.0], atol=1e-4)  # rpy pitch pi/2: z along +x


def test_scene_round_trips_through_dict(robot64):
    scene = load_scene(robot64, "thesis")
    again = make_scene(robot64, scene.to_dict())
    np.testing.assert_allclose(again.centres, scene.centres)
    np.testing.assert_allclose(again.q_goal, scene.q_goal)
    assert float(again.floor_height) == float(scene.floor_height)
    assert again.obstacle_names == scene.obstacle_names


def test_padding_keeps_distances(robot64):
    scene = load_scene(robot64, "thesis")
    padded = scene.padded(12)
    assert padded.centres.shape == (12, 3) and int(padded.mask.sum()) == scene.n_spheres
    q = np.asarray(scene.q_start)
    assert float(scenes.state_clearance(robot64, padded, q)[0]) == pytest.approx(float(scenes.state_clearance(robot64, scene, q)[0]))


@pytest.mark.parametrize(
    "data, message",
    [
        (task(obstacles=[{"spheres": [[0.0, 0.0, float("nan"), 0.1]]}]), "NaN"),
        (task(obstacles=[{"spheres": [[0.5, 0.5, 0.5, -0.1]]}]), "radius must be positive"),
        (task(obstacles=[{"spheres": [[0.5, 0.5, 0.1]]}]), "4 numbers"),
        (task(obstacles=[{"spheres": []}]), "non-empty"),
        (task(start={"q": [0.0] * 5}), "6 numbers"),
        (task(start={"q": [7.0, 0, 0, 0, 0, 0]}), "outside"),
        (task(obstacles=[{"spheres": [[0.38, 0.08, 0.45, 0.1]]}]), "start state is in collision"),
        (task(goal={"position": [3.0, 0.0, 0.0]}), "unreachable"),
        (task(goal={"position": [0.3, 0.1, 0.4], "quat": [1, 0, 0, 0]}), "unknown keys"),
        (task(floor_height=0.0), "below the floor"),
        (task(floor_height="low"), "floor_height"),
        ({"goal": scenes.THESIS_TASK["goal"]}, "missing 'start'"),
        (task(colour="red"), "unknown keys"),
    ],
)
def test_bad_scenes_are_rejected_with_one_line(robot64, data, message):
    with pytest.raises(SceneError, match=message) as info:
        make_scene(robot64, data, source="bad.toml")
    assert "\n" not in str(info.value)


def test_unknown_and_malformed_files(robot64, tmp_path):
    with pytest.raises(SceneError, match="unknown scene 'moon'"):
        load_scene(robot64, "moon")
    path = tmp_path / "broken.toml"
    path.write_text("name = \n")
    with pytest.raises(SceneError, match="malformed TOML"):
        load_scene(robot64, path)
    with pytest.raises(SceneError, match="does not exist"):
        load_scene(robot64, tmp_path / "missing.toml")


def test_random_scene_is_seeded_and_valid(robot64):
    a, b, c = random_scene(robot64, 3), random_scene(robot64, 3), random_scene(robot64, 4)
    np.testing.assert_array_equal(a.centres, b.centres)
    assert not np.array_equal(np.asarray(a.centres), np.asarray(c.centres))
    clearance, floor = scenes.state_clearance(robot64, a, np.stack([a.q_start, a.q_goal]))
    assert (np.asarray(clearance) > 0).all() and (np.asarray(floor) == 0).all()
    assert scenes.get_scene(robot64, "random:3").name == "random3"
    with pytest.raises(SceneError, match="integer seed"):
        scenes.get_scene(robot64, "random:x")


def test_capsules_follow_the_arm(robot64):
    q = np.array([0.3, -1.0, 1.0, 0.2, 0.5, 0.1])
    a, b = (np.asarray(v) for v in scenes.link_capsules(robot64, q))
    flange = np.asarray(ur5jax.forward_kinematics(robot64, q))[:3, 3]
    assert min(np.linalg.norm(a[-1] - flange), np.linalg.norm(b[-1] - flange)) < 1e-12  # last capsule ends at the flange
    assert a.shape == (len(robot64.capsule_names), 3)
    assert math.isclose(float(np.linalg.norm(b[3] - a[3])), 0.425, rel_tol=1e-12)  # upper arm length
