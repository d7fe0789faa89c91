"""Constant-curvature kinematics and the rigid chain that approximates it."""

import numpy as np
import pytest

from tendril.robot_sim import kinematics as km

LENGTHS_2 = [0.5, 0.5]
LENGTHS_3 = [0.3, 0.4, 0.35]


def random_config(rng, n, spatial):
    return [(rng.uniform(-np.pi, np.pi), rng.uniform(0, 2 * np.pi) if spatial else 0.0) for _ in range(n)]


def test_straight_robot_ends_at_its_length_pointing_up():
    pose = km.tip_pose([(0.0, 0.0), (0.0, 0.0)], LENGTHS_2)
    np.testing.assert_allclose(pose, km.translate_z(1.0), atol=1e-12)


def test_quarter_bend_reaches_two_over_pi_of_its_length_and_points_along_x():
    pose = km.tip_pose([(np.pi / 2, 0.0)], [0.7])
    np.testing.assert_allclose(pose[:3, 3], [0.7 * 2 / np.pi, 0.0, 0.7 * 2 / np.pi], atol=1e-12)
    np.testing.assert_allclose(pose[:3, 2], [1.0, 0.0, 0.0], atol=1e-12)


def test_bending_plane_turns_the_bend_about_z():
    pose = km.tip_pose([(np.pi / 2, np.pi / 2)], [1.0])
    np.testing.assert_allclose(pose[:3, 3], [0.0, 2 / np.pi, 2 / np.pi], atol=1e-12)


@pytest.mark.parametrize("lengths, spatial", [(LENGTHS_2, False), (LENGTHS_2, True), (LENGTHS_3, True)])
def test_chain_tip_stays_within_one_percent_of_length_of_the_arc(lengths, spatial):
    rng = np.random.default_rng(3)
    for _ in range(200):
        config = random_config(rng, len(lengths), spatial)
        arc = km.tip_pose(config, lengths)
        chain = km.chain_frames(config, lengths, 12)[-1]
        assert np.linalg.norm(chain[:3, 3] - arc[:3, 3]) < 0.01 * sum(lengths)
        np.testing.assert_allclose(chain[:3, :3], arc[:3, :3], atol=1e-9)  # half-angle ends: exact orientation


def test_chain_link_ends_lie_on_an_arc_of_the_right_bend():
    theta, k = np.pi, 12
    frames = km.chain_frames([(theta, 0.0)], [1.0], k)
    joints = np.array([f[:3, 3] for f in frames[1:-1]])  # first bend .. last bend
    joints = np.unique(joints.round(12), axis=0)
    radius = (1.0 / k) / (2 * np.sin(theta / (2 * k)))  # circumradius of the chord polygon
    centre = np.array([radius, 0.0, 0.0])
    np.testing.assert_allclose(np.linalg.norm(joints - centre, axis=1), radius, atol=1e-12)


def test_phi_changes_nothing_when_straight():
    reference = km.chain_frames([(0.0, 0.0), (0.4, 0.3)], LENGTHS_2, 12)
    for phi in (1.0, 2.5, 4.0):
        frames = km.chain_frames([(0.0, phi), (0.4, 0.3)], LENGTHS_2, 12)
        np.testing.assert_allclose(frames[-1], reference[-1], atol=1e-12)


def test_backbone_runs_from_base_to_tip():
    config = [(1.0, 0.5), (-2.0, 4.0)]
    points = km.backbone(config, LENGTHS_2)
    np.testing.assert_allclose(points[0], 0.0)
    np.testing.assert_allclose(points[-1], km.tip_pose(config, LENGTHS_2)[:3, 3], atol=1e-12)
    steps = np.linalg.norm(np.diff(points, axis=0), axis=1)
    assert steps.sum() == pytest.approx(1.0, rel=1e-2)  # a curve of the robot's length


def test_interpolation_turns_the_bending_plane_the_short_way():
    (bend, phi), = km.interpolate([(0.0, np.deg2rad(240))], [(1.0, 0.0)], 0.5)
    assert bend == pytest.approx(0.5)
    assert np.rad2deg(phi) == pytest.approx(300)
