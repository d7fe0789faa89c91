"""The scenario schema bounds the lattice from its value lists, before any lattice exists."""

import json
from importlib import resources

import pytest
from pydantic import ValidationError

from tendril.core.scenario import Scenario


def spatial_dict() -> dict:
    return json.loads(resources.files("tendril.scenarios").joinpath("spatial.json").read_text())


def with_sections(data: dict, sections: list[dict]) -> dict:
    return {**data, "robot": {**data["robot"], "sections": sections}}


def section(i: int, values: int, planes: int | None) -> dict:
    out = {"name": f"s{i}", "length_m": 0.25, "bending_deg": [float(v) for v in range(values)]}
    if planes is not None:
        out["phi_deg"] = [float(5 * v) for v in range(planes)]
    return out


def test_a_lattice_over_the_bound_is_refused_by_the_schema():
    huge = with_sections(spatial_dict(), [section(i, 7, 7) for i in range(4)])
    with pytest.raises(ValidationError, match=r"the lattice would have 5764801 states .*at most 100000") as info:
        Scenario.model_validate(huge)
    assert [e["loc"] for e in info.value.errors()] == [("robot",)]


def test_a_dof_over_the_bound_is_refused_by_its_field():
    wide = with_sections(spatial_dict(), [section(0, 65, None)])
    with pytest.raises(ValidationError, match="at most 64 items") as info:
        Scenario.model_validate(wide)
    assert info.value.errors()[0]["loc"] == ("robot", "sections", 0, "bending_deg")


def test_lattices_within_the_bound_load_as_before():
    near = Scenario.model_validate(with_sections(spatial_dict(), [section(0, 50, 40), section(1, 50, None)]))
    assert near.robot.dof_sizes() == [50, 40, 50] and near.lattice().n_states == 100_000
    spatial = Scenario.model_validate(spatial_dict())
    assert spatial.lattice().describe()["states"] == [f"S{k}" for k in range(1, 136)]


def test_virtual_states_are_checked_without_listing_the_lattice():
    data = spatial_dict()
    ok = Scenario.model_validate({**data, "virtual_obstacles": {"states": ["S135", "S7", "S1"]}})
    assert ok.virtual_state_indices() == [0, 6, 134]
    for bad in ("S136", "S0", "S07"):
        with pytest.raises(ValidationError, match=f"unknown states \\['{bad}'\\]"):
            Scenario.model_validate({**data, "virtual_obstacles": {"states": [bad]}})
