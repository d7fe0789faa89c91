"""The tip camera: the paper's planar visible set, image orientation, caching, aliasing."""

import os
import subprocess
import sys

import numpy as np
import pytest

from tendril.core.features import goal_mask, image_features

S5, S8, S9, S12 = 4, 7, 8, 11


def test_starts_straight_and_renders_the_scenario_camera(make_scene):
    scene = make_scene()
    assert scene.state == S8 and scene.lattice.configuration(S8) == [(0.0, 0.0), (0.0, 0.0)]
    image = scene.render()
    camera = scene.scenario.camera
    assert image.shape == (camera.height, camera.width, 3) and image.dtype == np.uint8


def test_exactly_s5_s9_s12_see_the_goal_in_the_papers_order(planar_features):
    s_obj = planar_features[:, 1]
    assert set(np.flatnonzero(s_obj > 0)) == {S5, S9, S12}
    assert s_obj[S12] > s_obj[S9] > s_obj[S5]
    assert s_obj[S12] == 1.0  # paper: 1.0, 0.36, 0.05
    assert s_obj[S9] == pytest.approx(0.36, abs=0.03)
    assert 0.0 < s_obj[S5] <= 0.05


DOWN, UP, HORIZONTAL = (1, 5, 9, 13), (3, 7, 11), (0, 2, 4, 6, 8, 10, 12, 14)


def test_the_room_gives_the_papers_brightness_cues(planar_features):
    """Views that look down see the dark floor, those that look up the sky, horizontal ones half of each."""
    i_avg, s_obj = planar_features.T
    assert i_avg[list(DOWN)].max() < 0.05
    assert i_avg[list(UP)].min() > 0.75
    horizontal = i_avg[list(HORIZONTAL)]
    assert 0.3 < horizontal.min() and horizontal.max() < 0.45 and horizontal.max() - horizontal.min() < 0.1
    assert i_avg[S12] > i_avg[S8] and i_avg[S9] > i_avg[S5] > i_avg[S5 - 2]  # the goal is brighter than the sky


def test_goal_appears_where_the_tip_pose_projects_it(planar_scene):
    """Checks the camera's mounting: looks along tip z, image up = -x of the tip frame."""
    scenario = planar_scene.scenario
    planar_scene.set_state(S9)
    mask = goal_mask(planar_scene.render(), scenario.segmentation)
    planar_scene.set_state(S8)
    rows, cols = np.nonzero(mask)
    tip = planar_scene.tip_pose(S9)
    goal = np.linalg.inv(tip) @ np.array([*scenario.goal.position_m, 1.0])
    forward, up, left = goal[2] - scenario.robot.radius_m, -goal[0], goal[1]
    focal = (scenario.camera.height / 2) / np.tan(np.deg2rad(scenario.camera.fov_deg) / 2)
    expected_row = scenario.camera.height / 2 - focal * up / forward
    expected_col = scenario.camera.width / 2 - focal * left / forward
    assert rows.mean() + 0.5 == pytest.approx(expected_row, abs=1.5)
    assert cols.mean() + 0.5 == pytest.approx(expected_col, abs=1.5)
    assert expected_row > scenario.camera.height / 2  # tip looks along +x from above the goal: it is "down"


def test_render_is_the_same_with_and_without_the_cache(planar_scene, make_scene):
    uncached = make_scene(cache_images=False)
    for state in (S5, S12):
        planar_scene.set_state(state)
        uncached.set_state(state)
        assert np.array_equal(planar_scene.render(), uncached.render())
        assert np.array_equal(uncached.render(), uncached.render())
    planar_scene.set_state(S8)


def test_moving_the_goal_invalidates_cached_pictures(make_scene):
    scene = make_scene()
    scene.set_state(S9)
    before = scene.render()
    scene.move_goal((0.8, 0.0, -1.0))
    assert image_features(scene.render(), scene.scenario.segmentation)[1] == 0.0
    scene.move_goal((0.8, 0.0, 1.0))
    assert np.array_equal(scene.render(), before)


def test_scenes_in_one_process_are_independent(planar_scene, planar_features, make_scene):
    """A goal mirrored to the right is seen by the mirrored states, S4, S7 and S11."""
    mirrored = make_scene(goal={**planar_scene.scenario.goal.model_dump(), "position_m": (-0.8, 0.0, 1.0)})
    s_obj = []
    for state in range(mirrored.lattice.n_states):
        mirrored.set_state(state)
        s_obj.append(image_features(mirrored.render(), mirrored.scenario.segmentation)[1])
    assert set(np.flatnonzero(s_obj)) == {3, 6, 10}
    np.testing.assert_allclose([s_obj[10], s_obj[6], s_obj[3]], planar_features[[S5, S9, S12], 1], atol=0.05)
    planar_scene.set_state(S12)
    assert image_features(planar_scene.render(), planar_scene.scenario.segmentation)[1] == 1.0
    planar_scene.set_state(S8)


def test_spatial_straight_sections_look_the_same_whatever_their_bending_plane(make_scene):
    scene = make_scene("spatial")
    lattice = scene.lattice
    groups: dict[tuple, list[int]] = {}
    for state in range(lattice.n_states):
        shape = tuple((round(b, 9), round(p, 9) if b else 0.0) for b, p in lattice.configuration(state))
        groups.setdefault(shape, []).append(state)
    assert max(len(g) for g in groups.values()) == 9  # the straight robot, 3 x 3 bending planes
    seen = 0
    for states in groups.values():
        scene.set_state(states[0])
        reference = scene.render()
        seen += image_features(reference, scene.scenario.segmentation)[1] > 0
        for state in states[1:]:
            scene.set_state(state)
            assert np.array_equal(scene.render(), reference), lattice.state_names[state]
    assert seen > 0  # the spatial goal is visible from some configurations


def test_missing_vulkan_driver_names_the_fix():
    code = "from tendril.files import load_scenario; from tendril.robot_sim.scene import TendrilScene; TendrilScene(load_scenario('planar'))"
    env = {**os.environ, "VK_ICD_FILENAMES": "/nonexistent/icd.json", "VK_DRIVER_FILES": "/nonexistent/icd.json"}
    result = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=120)
    assert result.returncode != 0
    assert "RenderingUnavailable: no Vulkan device" in result.stderr
    assert "scripts/setup.sh" in result.stderr


def test_the_spatial_goal_fills_s_obj_from_five_states(make_scene):
    """docs/world.md: 14 states see the spatial goal; S49, S64, S79 (one aliased tip), S117 and S131 fill S_obj."""
    scene = make_scene("spatial")
    s_obj = []
    for state in range(scene.lattice.n_states):
        scene.set_state(state)
        s_obj.append(image_features(scene.render(), scene.scenario.segmentation)[1])
    s_obj = np.array(s_obj)
    names = scene.lattice.state_names
    assert {names[s] for s in np.flatnonzero(s_obj == 1.0)} == {"S49", "S64", "S79", "S117", "S131"}
    assert np.count_nonzero(s_obj) == 14
