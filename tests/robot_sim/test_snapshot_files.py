"""write_snapshot: a valid feature table and a mosaic, from the real renderer."""

import cv2
import numpy as np

from tendril.files import load_feature_table, load_scenario
from tendril.robot_sim.snapshot import mosaic_grid, write_snapshot

SWEPT_BOX = {"shape": "box", "position_m": (0.266, 0.0, 1.33), "half_size_m": (0.042, 0.042, 0.042)}


def test_snapshot_writes_a_table_the_learner_accepts(tmp_path, planar_scene, planar_features):
    base = load_scenario("planar")
    scenario = type(base).model_validate(
        {**base.model_dump(), "obstacles": [SWEPT_BOX], "virtual_obstacles": {"states": ["S3"]}}
    )
    data = write_snapshot(scenario, tmp_path)
    table = load_feature_table(tmp_path / "features.json")
    table.check_against(scenario.lattice())
    assert table.model_dump(mode="json") == data
    assert set(np.flatnonzero(table.S_obj)) == {4, 8, 11}
    np.testing.assert_allclose(table.S_obj, planar_features[:, 1], atol=0.02)  # the box hides nothing
    lattice = scenario.lattice()
    blocked = {(s, lattice.action_names[a], lattice.state_names[lattice.neighbours[s, a]]) for s, a in table.blocked}
    assert (7, "right", "S9") in blocked and (8, "left", "S8") in blocked  # both ways through the box
    into_s3 = {(s, a) for s in range(lattice.n_states) for a in range(lattice.n_actions)
               if lattice.neighbours[s, a] == 2 and s != 2}
    assert into_s3 <= set(table.blocked)  # moves into a forbidden state are blocked too
    mosaic = cv2.imread(str(tmp_path / "mosaic.png"))
    assert mosaic is not None and mosaic.shape[1] > mosaic.shape[0] > 300


def test_mosaic_grid_follows_table_one():
    assert mosaic_grid(load_scenario("planar").lattice()) == (3, 5)
    assert mosaic_grid(load_scenario("spatial").lattice()) == (9, 15)
