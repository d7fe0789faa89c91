"""Loading scenario and feature-table files, with errors that name the bad field."""

from __future__ import annotations

import json
import os
import threading
from importlib import resources
from pathlib import Path
from typing import TypeVar

from pydantic import BaseModel, ValidationError

from .core.feature_table import FeatureTable
from .core.scenario import Scenario
from .errors import InputError

Model = TypeVar("Model", bound=BaseModel)


def builtin_scenarios() -> list[str]:
    return sorted(p.name[:-5] for p in resources.files("tendril.scenarios").iterdir() if p.name.endswith(".json"))


def load_scenario(name_or_path: str | Path) -> Scenario:
    """A built-in scenario by name (``planar``, ``spatial``, ...) or a JSON file."""
    text = str(name_or_path)
    if text in builtin_scenarios():
        source = resources.files("tendril.scenarios").joinpath(f"{text}.json")
        return parse_model(Scenario, source.read_text(), f"built-in scenario {text!r}")
    path = Path(text)
    if not path.exists():
        raise InputError(f"no scenario {text!r}: not a built-in ({', '.join(builtin_scenarios())}) nor a file")
    return parse_model(Scenario, _read(path), f"scenario file {path}")


def load_feature_table(path: str | Path) -> FeatureTable:
    path = Path(path)
    if not path.exists():
        raise InputError(f"feature table {path} does not exist")
    return parse_model(FeatureTable, _read(path), f"feature table {path}")


def parse_model(model: type[Model], text: str, what: str) -> Model:
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise InputError(f"{what} is not valid JSON: {exc.msg} at line {exc.lineno}, column {exc.colno}") from None
    try:
        return model.model_validate(data)
    except ValidationError as exc:
        raise InputError(f"{what} is invalid:\n{describe_validation_error(exc)}") from None


def describe_validation_error(exc: ValidationError) -> str:
    lines = []
    for err in exc.errors():
        where = ".".join(str(p) for p in err["loc"]) or "(top level)"
        lines.append(f"  - {where}: {err['msg']}")
    return "\n".join(lines)


def write_json(path: Path, data: object) -> None:
    """Write JSON atomically: a reader sees the old file or the new one, never half."""
    path.parent.mkdir(parents=True, exist_ok=True)
    # a name of its own per writer, so two threads writing one file never share a temporary
    tmp = path.with_name(f".{path.name}.{os.getpid()}.{threading.get_ident()}.tmp")
    tmp.write_text(json.dumps(data, indent=1) + "\n")
    tmp.replace(path)


def _read(path: Path) -> str:
    try:
        return path.read_text()
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"cannot read {path}: {exc}") from None
