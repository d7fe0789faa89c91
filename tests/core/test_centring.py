"""The centring feature dC (Sec. IV.A): its cue C, its reward term, its place in Phi and in the scenario."""

import numpy as np
import pytest
from pydantic import ValidationError

from tendril.core.feature_table import FeatureTable, FeatureTableEnv
from tendril.core.features import (NO_GOAL_CENTRE_DISTANCE, FeatureMemory, centre_distance, image_features,
                                   state_action_features)
from tendril.core.policy import linear
from tendril.core.rewards import CENTRING_REWARD, centring_reward, reward
from tendril.core.scenario import Learning, Segmentation
from tendril.files import load_scenario

GOAL_RGB = (137, 255, 255)  # the rendered goal's colour (docs/world.md), inside the default HSV range
SKY = (210, 210, 210)


def frame(blobs: list[tuple[int, int, int]], size: tuple[int, int] = (64, 64)) -> np.ndarray:
    """A grey frame with square goal blobs (row, column, side) at their top-left corners."""
    image = np.full(size + (3,), SKY, np.uint8)
    for row, col, side in blobs:
        image[row:row + side, col:col + side] = GOAL_RGB
    return image


def test_a_goal_at_the_centre_is_zero_and_the_distance_is_over_the_half_diagonal():
    seg = Segmentation()
    assert centre_distance(frame([(30, 30, 4)]), seg) == 0.0  # pixels 30..33: centroid 32.0 = the centre
    # a blob of 2 x 2 pixels at the top-left corner: centroid at pixel centre 1.0, i.e. 31 px off on each axis
    assert centre_distance(frame([(0, 0, 2)]), seg) == pytest.approx(np.hypot(31, 31) / np.hypot(32, 32))
    # 16 px right of the centre on a 64 x 32 frame: 16 / hypot(32, 16)
    assert centre_distance(frame([(14, 46, 4)], (32, 64)), seg) == pytest.approx(16 / np.hypot(32, 16))


def test_the_centroid_is_that_of_every_goal_pixel():
    # two equal blobs left and right of the centre at the same height balance out
    assert centre_distance(frame([(30, 10, 4), (30, 50, 4)]), Segmentation()) == 0.0


def test_no_goal_seen_is_the_defined_value_like_s_obj_zero():
    seg = Segmentation(min_pixels=5)
    assert centre_distance(frame([]), seg) == NO_GOAL_CENTRE_DISTANCE == 1.0
    few = frame([(30, 30, 2)])  # 4 pixels, fewer than min_pixels: no goal for S_obj, none for C
    assert image_features(few, seg)[1] == 0.0 and centre_distance(few, seg) == 1.0
    assert centre_distance(frame([(30, 30, 3)]), seg) < 0.05


def test_a_bad_image_is_refused():
    with pytest.raises(ValueError, match="uint8 RGB"):
        centre_distance(np.zeros((8, 8), np.uint8), Segmentation())


def test_the_reward_term_pays_for_centring_and_charges_for_the_opposite():
    assert centring_reward(0.6, 0.1) == pytest.approx(CENTRING_REWARD * 0.5) and centring_reward(0.6, 0.1) > 0
    assert centring_reward(0.1, 0.6) < 0
    assert centring_reward(1.0, 1.0) == 0.0  # between two states that do not see the goal
    # entering a goal view from nowhere adds to Eq. 1's +5; leaving one adds to its -5
    assert reward(True, True, 0.0, 0.5) + centring_reward(1.0, 0.2) > 5.0
    assert reward(True, True, 0.5, 0.0) + centring_reward(0.2, 1.0) < -5.0


def test_phi_gets_dc_as_a_fourth_column_only_with_a_centre_memory():
    lattice = load_scenario("planar").lattice()
    memory = FeatureMemory.empty(lattice, centring=True)
    memory.seen[[7, 8]] = True
    memory.s_obj[[7, 8]] = 0.0, 1.0
    memory.centre[[7, 8]] = 1.0, 0.25
    phi = state_action_features(lattice, memory, np.asarray(7))
    into_s9 = int(np.flatnonzero(lattice.neighbours[7] == 8)[0])
    assert phi.shape == (lattice.n_actions, 4)
    assert phi[into_s9].tolist() == [0.0, 1.0, 0.0, -0.75]
    assert (phi[lattice.stay_actions] == 0).all()
    three = FeatureMemory(memory.seen, memory.i_avg, memory.s_obj, memory.blocked)
    assert np.array_equal(state_action_features(lattice, three, np.asarray(7)), phi[..., :3])


def test_linear_adds_the_fourth_term_and_keeps_three_as_they_were():
    phi = np.array([[0.1, 0.2, 1.0, -0.5]])
    assert linear(phi, np.array([1.0, 2.0, 3.0, 4.0]))[0] == pytest.approx(0.1 + 0.4 + 3.0 - 2.0)
    three = phi[:, :3]
    theta = np.array([0.3, 0.7, -1.1])
    assert linear(three, theta)[0] == three[0, 0] * theta[0] + three[0, 1] * theta[1] + three[0, 2] * theta[2]


def test_a_three_feature_memory_checkpoints_as_before_and_a_four_feature_one_round_trips():
    lattice = load_scenario("planar").lattice()
    assert set(FeatureMemory.empty(lattice).to_dict()) == {"seen", "i_avg", "s_obj", "blocked"}
    memory = FeatureMemory.empty(lattice, centring=True)
    memory.centre[3] = 0.4
    again = FeatureMemory.from_dict(memory.to_dict())
    assert again.n_features == 4 and again.centre[3] == 0.4


def test_features_default_to_the_papers_and_leave_a_dump_unchanged():
    learning = Learning()
    assert learning.features == ("dI_avg", "dS_obj", "B") and not learning.centring
    assert "features" not in learning.model_dump()
    four = Learning(features=["dI_avg", "dS_obj", "B", "dC"])
    assert four.centring and four.theta0 == four.w0 == (0.0, 0.0, 0.0, 0.0)
    assert Learning.model_validate_json(four.model_dump_json()) == four


@pytest.mark.parametrize("fields, message", [
    ({"features": ["dS_obj", "dI_avg", "B"]}, "the paper's, in that order"),
    ({"features": ["dI_avg", "dS_obj", "B", "dX"]}, "optionally followed by 'dC'"),
    ({"features": ["dI_avg", "dS_obj", "B", "dC", "dC"]}, "optionally followed by 'dC'"),
    ({"features": ["dI_avg", "dS_obj"]}, "the paper's, in that order"),
    ({"features": ["dI_avg", "dS_obj", "B", "dC"], "theta0": [0, 0, 0]},
     "theta0 has 3 components; learning.features names 4"),
    ({"theta0": [0, 0, 0, 1]}, "theta0 has 4 components; learning.features names 3"),
    ({"features": ["dI_avg", "dS_obj", "B", "dC"], "w0": [0, 0, 0]}, "w0 has 3 components"),
])
def test_bad_features_or_coefficients_are_refused_clearly(fields, message):
    with pytest.raises(ValidationError, match=message):
        Learning(**fields)


def test_the_shipped_centring_scenario_learns_four_features():
    assert load_scenario("planar-centring").learning.features[-1] == "dC"


def test_a_feature_table_carries_c_optionally_and_checks_it():
    names = [f"S{k}" for k in range(1, 16)]
    plain = FeatureTable(states=names, I_avg=[0.5] * 15, S_obj=[0.0] * 15)
    assert "C" not in plain.model_dump()
    env = FeatureTableEnv(load_scenario("planar").lattice(), plain)
    with pytest.raises(ValueError, match="no C"):
        env.centre_distances(np.asarray([0]))
    with pytest.raises(ValidationError, match="C has 2 values"):
        FeatureTable(states=names, I_avg=[0.5] * 15, S_obj=[0.0] * 15, C=[1.0, 1.0])
    with pytest.raises(ValidationError, match=r"C must lie in \[0, 1\]"):
        FeatureTable(states=names, I_avg=[0.5] * 15, S_obj=[0.0] * 15, C=[1.5] * 15)
