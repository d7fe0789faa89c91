"""The layers of docs/architecture.md, as import-linter checks them (scripts/lint-imports)."""

import shutil
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
LINT = REPO / "scripts" / "lint-imports"
PYPROJECT = tomllib.loads((REPO / "pyproject.toml").read_text())


def lint(tree: Path = REPO) -> subprocess.CompletedProcess:
    env = {"PATH": str(Path(sys.executable).parent), "TENDRIL_LINT_TREE": str(tree)}
    return subprocess.run([sys.executable, str(LINT)], capture_output=True, text=True, env=env, timeout=300)


def copy_of_the_source(tmp_path: Path) -> Path:
    shutil.copy(REPO / "pyproject.toml", tmp_path)
    for folder in {f.split("/")[0] for f in PYPROJECT["tool"]["setuptools"]["package-dir"].values()}:
        shutil.copytree(REPO / folder, tmp_path / folder, ignore=shutil.ignore_patterns("__pycache__"))
    return tmp_path


def test_the_layers_hold():
    result = lint()
    assert result.returncode == 0, result.stdout + result.stderr
    assert "Contracts: 2 kept, 0 broken." in result.stdout


@pytest.mark.parametrize("module, line, broken", [
    ("src/tendril/wire.py", "from tendril.api import schemas", "tendril.wire -> tendril.api.schemas"),
    ("services/learner/run.py", "import tendril.robot_sim.scene", "tendril.learner.run -> tendril.robot_sim.scene"),
    ("services/robot_sim/world.py", "from tendril.experiments import pipeline", "tendril.robot_sim.world -> tendril.experiments"),
    ("src/tendril/core/qac.py", "import zenoh", "tendril.core.qac -> zenoh"),
])
def test_an_import_against_the_layers_fails_the_check(tmp_path, module, line, broken):
    tree = copy_of_the_source(tmp_path)
    source = tree / module
    source.write_text(source.read_text() + f"\n{line}  # deliberate violation\n")
    result = lint(tree)
    assert result.returncode == 1, result.stdout + result.stderr
    assert broken in result.stdout


def test_every_module_of_the_package_has_a_layer():
    contract = next(c for c in PYPROJECT["tool"]["importlinter"]["contracts"] if c["type"] == "layers")
    placed = {m.strip() for layer in contract["layers"] for m in layer.replace("|", ":").split(":")}
    top = REPO / "src" / "tendril"
    found = {f"tendril.{p.stem}" for p in top.glob("*.py") if p.stem != "__init__"}
    found |= {f"tendril.{p.parent.name}" for p in top.glob("*/__init__.py")}
    found |= {f"tendril.{name.split('.')[1]}" for name in PYPROJECT["tool"]["setuptools"]["package-dir"] if "." in name}
    assert found - placed == set(), "modules with no layer in pyproject's [tool.importlinter]"


def test_imports_across_folders_are_absolute():
    """A relative import stays in its folder (`from .x`); `from ..x` hides which layer it reaches."""
    upward = [f"{path.relative_to(REPO)}:{n}" for top in ("src", "services") for path in (REPO / top).rglob("*.py")
              for n, line in enumerate(path.read_text().splitlines(), 1) if line.lstrip().startswith("from ..")]
    assert upward == []
