"""check_transition: physical obstacles through SAPIEN contacts, virtual ones by state and region."""

import numpy as np
import pytest

from tendril.core.scenario import Box, Capsule, Sphere
from tendril.files import load_scenario

S7, S8, S9 = 6, 7, 8
# The obstacles below are placed for sections of 0.5 m (the shipped planar robot has 0.7 m ones).
HALF_METRE = load_scenario("planar").robot.model_dump()
HALF_METRE["sections"] = [{**section, "length_m": 0.5} for section in HALF_METRE["sections"]]
# S8 -> S9 bends the distal section from straight up to 90 deg towards +x. Halfway,
# its tip passes (0.19, 0, 0.95); neither end configuration comes near there.
SWEPT_BOX = Box(shape="box", position_m=(0.19, 0.0, 0.95), half_size_m=(0.03, 0.03, 0.03))
# 5 mm beside the straight robot (inside PhysX's contact offset, so reported with a gap)
NEAR_MISS_BOX = Box(shape="box", position_m=(0.035, 0.0, 0.65), half_size_m=(0.025, 0.05, 0.05))


@pytest.fixture
def planar_with(make_scene):
    def make(obstacles=(), states=(), regions=()):
        return make_scene(
            robot=HALF_METRE,
            obstacles=[o.model_dump() for o in obstacles],
            virtual_obstacles={"states": list(states), "regions": list(regions)},
        )

    return make


def test_free_scene_allows_every_lattice_move(planar_scene):
    lattice = planar_scene.lattice
    for state in range(lattice.n_states):
        for target in lattice.neighbours[state]:
            if target >= 0:
                assert planar_scene.check_transition(state, int(target)) is None


def test_box_swept_by_the_motion_blocks_it_though_neither_end_touches(planar_with):
    scene = planar_with([SWEPT_BOX])
    assert scene.check_transition(S8, S8) is None
    assert scene.check_transition(S9, S9) is None
    assert scene.check_transition(S8, S9) == "collision"
    assert scene.check_transition(S9, S8) == "collision"
    assert scene.check_transition(S8, S7) is None  # bends the other way


def test_a_near_miss_is_no_collision_but_moving_into_it_is(planar_with):
    scene = planar_with([NEAR_MISS_BOX])
    assert scene.check_transition(S8, S8) is None
    assert scene.check_transition(S8, S7) is None
    assert scene.check_transition(S8, S9) == "collision"


@pytest.mark.parametrize(
    "obstacle",
    [
        Sphere(shape="sphere", position_m=(0.19, 0.0, 0.95), radius_m=0.03),
        Capsule(shape="capsule", position_m=(0.19, 0.0, 0.95), radius_m=0.02, half_length_m=0.1),
    ],
)
def test_spheres_and_capsules_block_too(planar_with, obstacle):
    scene = planar_with([obstacle])
    assert scene.check_transition(S8, S9) == "collision"
    assert scene.check_transition(S8, S7) is None


def test_checks_leave_the_state_and_the_picture_alone(planar_with):
    scene = planar_with([SWEPT_BOX])
    scene.set_state(S8)
    before = scene.render()
    scene.cache_images = False
    assert scene.check_transition(S8, S9) == "collision"
    assert scene.state == S8
    assert np.array_equal(scene.render(), before)


def test_obstacles_added_and_removed_at_run_time(make_scene):
    scene = make_scene(robot=HALF_METRE)
    index = scene.add_obstacle(SWEPT_BOX)
    assert scene.check_transition(S8, S9) == "collision"
    assert scene.scenario.obstacles[index] == SWEPT_BOX
    scene.remove_obstacle(index)
    assert scene.check_transition(S8, S9) is None
    assert scene.scenario.obstacles == []


def test_forbidden_state_is_virtual(planar_with):
    scene = planar_with(states=["S9"])
    assert scene.check_transition(S8, S9) == "virtual"
    assert scene.check_transition(S8, S7) is None


def test_forbidden_region_on_the_way_is_virtual(planar_with):
    region = {"min_m": (0.16, -0.03, 0.92), "max_m": (0.22, 0.03, 0.98)}  # the swept box's place
    scene = planar_with(regions=[region])
    assert scene.check_transition(S8, S9) == "virtual"
    assert scene.check_transition(S9, S8) == "virtual"
    assert scene.check_transition(S8, S7) is None
    assert scene.check_transition(S9, S9) is None


def test_forbidden_region_at_the_target_is_virtual(planar_with):
    region = {"min_m": (0.25, -0.1, 0.75), "max_m": (0.4, 0.1, 0.9)}  # around S9's tip (0.32, 0, 0.82)
    scene = planar_with(regions=[region])
    assert scene.check_transition(S9, S9) == "virtual"
    assert scene.check_transition(S8, S7) is None


def test_tip_pose_does_not_move_the_robot(planar_scene):
    pose = planar_scene.tip_pose(S9)
    length = planar_scene.lattice.section_lengths[0]  # a quarter circle of radius 2 L / pi after a straight L
    np.testing.assert_allclose(pose[:3, 3], [2 * length / np.pi, 0.0, length + 2 * length / np.pi], atol=3e-3)
    np.testing.assert_allclose(pose[:3, 2], [1.0, 0.0, 0.0], atol=1e-9)
    assert planar_scene.state == S8
