import json
import subprocess
import sys

import pytest

from tendril.errors import InputError
from tendril.files import load_feature_table, load_scenario


def write(tmp_path, name, data):
    path = tmp_path / name
    path.write_text(data if isinstance(data, str) else json.dumps(data))
    return path


def planar_dict():
    return load_scenario("planar").model_dump()


def test_builtin_scenarios_load():
    assert load_scenario("planar").lattice().n_states == 15
    assert load_scenario("spatial").learning.beta == 0.2


@pytest.mark.parametrize("mutate, field", [
    (lambda d: d["learning"].update(alpha=-1), "learning.alpha"),
    (lambda d: d["robot"]["sections"][0].update(bending_deg=[0, 0]), "robot.sections.0.bending_deg"),
    (lambda d: d.update(colour="blue"), "colour"),
    (lambda d: d["goal"].update(position_m=[0, 1]), "goal.position_m"),
    (lambda d: d["virtual_obstacles"].update(states=["S99"]), "S99"),
    (lambda d: d["robot"].update(action_labels=["a", "b"]), "action_labels"),
])
def test_bad_scenarios_name_the_field(tmp_path, mutate, field):
    data = planar_dict()
    mutate(data)
    with pytest.raises(InputError, match=field.replace(".", r"\.")):
        load_scenario(write(tmp_path, "bad.json", data))


def test_unreadable_inputs(tmp_path):
    with pytest.raises(InputError, match="not valid JSON"):
        load_scenario(write(tmp_path, "s.json", "{nope"))
    with pytest.raises(InputError, match="no scenario"):
        load_scenario("no-such-scenario")
    with pytest.raises(InputError, match="S_obj has 1 values for 2 states"):
        load_feature_table(write(tmp_path, "f.json", {"states": ["S1", "S2"], "I_avg": [0, 0], "S_obj": [0]}))
    with pytest.raises(InputError, match="blocked"):
        load_feature_table(write(tmp_path, "g.json", {"states": ["S1"], "I_avg": [0], "S_obj": [0], "blocked": [[4, 0]]}))
    with pytest.raises(InputError, match="NaN|finite"):
        load_feature_table(write(tmp_path, "h.json", '{"states": ["S1"], "I_avg": [NaN], "S_obj": [0]}'))


def test_cli_reports_bad_files_without_a_traceback(tmp_path):
    bad = write(tmp_path, "f.json", {"states": ["S1"], "I_avg": [3], "S_obj": [0]})
    proc = subprocess.run([sys.executable, "-m", "tendril", "experiment", "planar", "--features", str(bad),
                           "--out", str(tmp_path / "out")], capture_output=True, text=True)
    assert proc.returncode == 2
    assert "I_avg must lie in [0, 1]" in proc.stderr and "Traceback" not in proc.stderr
