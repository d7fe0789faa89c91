import numpy as np
import pytest

from tendril.core.features import FeatureMemory, image_features, state_action_features
from tendril.core.scenario import Segmentation

BLUE = (25, 90, 255)  # the goal's colour in RGB


def frame(size=64, value=0):
    return np.full((size, size, 3), value, np.uint8)


def test_black_and_grey_frames():
    seg = Segmentation()
    assert image_features(frame(), seg) == (0.0, 0.0)
    i_avg, s_obj = image_features(frame(value=51), seg)
    assert i_avg == pytest.approx(0.2, abs=1e-3) and s_obj == 0.0


@pytest.mark.parametrize("side, expected", [(8, 64 / 4096 / 0.1), (16, 256 / 4096 / 0.1), (30, 1.0)])
def test_goal_area_scaled_and_saturated(side, expected):
    img = frame()
    img[10:10 + side, 20:20 + side] = BLUE
    _, s_obj = image_features(img, Segmentation())
    assert s_obj == pytest.approx(expected)


def test_other_colours_and_tiny_blobs_are_not_the_goal():
    img = frame()
    img[0:20, 0:20] = (255, 40, 40)  # bright red
    assert image_features(img, Segmentation())[1] == 0.0
    img[30:32, 30:32] = BLUE  # 4 goal pixels
    assert image_features(img, Segmentation(min_pixels=5))[1] == 0.0
    assert image_features(img, Segmentation(min_pixels=4))[1] > 0.0


def test_rejects_non_rgb():
    with pytest.raises(ValueError, match="uint8 RGB"):
        image_features(np.zeros((4, 4)), Segmentation())


def test_state_action_features_from_memory(planar):
    lat = planar.lattice()
    mem = FeatureMemory.empty(lat)
    s = 8  # S9: all four neighbours exist
    for state, i, o in [(8, 0.3, 0.36), (3, 0.1, 0.0)]:
        mem.seen[state], mem.i_avg[state], mem.s_obj[state] = True, i, o
    mem.blocked[8, 3] = True  # left from S9 was reported invalid
    phi = state_action_features(lat, mem, np.asarray(s))
    up, stay, down, left, _, right = phi
    assert up == pytest.approx([0.1 - 0.3, -0.36, 0.0])  # observed neighbour S4
    assert stay.tolist() == [0.0, 0.0, 0.0]
    assert down.tolist() == [0.0, 0.0, 0.0]  # unseen neighbour: no change
    assert left.tolist() == [0.0, 0.0, 1.0]  # blocked
    phi_corner = state_action_features(lat, mem, np.asarray(0))
    assert phi_corner[0].tolist() == [0.0, 0.0, 1.0]  # off the lattice


def test_memory_round_trips_through_json_types(planar):
    mem = FeatureMemory.empty(planar.lattice())
    mem.seen[3], mem.i_avg[3], mem.blocked[2, 1] = True, 0.25, True
    back = FeatureMemory.from_dict(mem.to_dict())
    assert all(np.array_equal(getattr(back, k), getattr(mem, k)) for k in ("seen", "i_avg", "s_obj", "blocked"))
