"""With every extension off, Table I is what it was before the extensions existed, bit for bit.

The golden file was written by the code of the commit before the centring feature, the motion
model and the three-section scenarios (it says which); this run's numbers must equal it exactly,
not approximately. Regenerate it only for a change that is meant to alter learning.
"""

import hashlib
import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).parents[2]
FEATURES = ROOT / "scenarios" / "features" / "planar-paper.json"
GOLDEN = json.loads((Path(__file__).parent / "golden" / "planar_paper_table.json").read_text())


@pytest.mark.parametrize("seed", sorted(GOLDEN["seeds"]))
def test_table_i_with_the_switches_off_equals_the_one_from_before_them(tmp_path, seed):
    proc = subprocess.run([sys.executable, "-m", "tendril", "experiment", "planar", "--features", str(FEATURES),
                           "--out", str(tmp_path), "--seed", seed], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    table = json.loads((tmp_path / "table.json").read_text())
    theta = json.loads((tmp_path / "theta.json").read_text())
    golden = GOLDEN["seeds"][seed]
    assert table["percent"] == golden["percent"] and table["percent_memory"] == golden["percent_memory"]
    assert theta["mean_theta"][-1] == golden["final_mean_theta"]
    assert hashlib.sha256(json.dumps(theta["final_theta"]).encode()).hexdigest() == golden["final_theta_sha256"]
