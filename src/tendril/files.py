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
    """A built-in scenario by name (``planar``, ``spatial``, ...) or a JSON file.

    A file may start from another scenario with ``"extends": "<name or file>"``
    and give only what differs: objects merge field by field, lists replace.
    """
    what, data = _scenario_data(str(name_or_path), depth=0)
    try:
        return Scenario.model_validate(data)
    except ValidationError as exc:
        raise InputError(f"{what} is invalid:\n{describe_validation_error(exc)}") from None


def _scenario_data(ref: str, depth: int) -> tuple[str, dict]:
    if depth > 8:
        raise InputError(f"scenario {ref!r}: 'extends' nests more than 8 deep (a cycle?)")
    if ref in builtin_scenarios():
        what, text = f"built-in scenario {ref!r}", resources.files("tendril.scenarios").joinpath(f"{ref}.json").read_text()
    else:
        path = Path(ref)
        if not path.exists():
            raise InputError(f"no scenario {ref!r}: not a built-in ({', '.join(builtin_scenarios())}) nor a file")
        what, text = f"scenario file {path}", _read(path)
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise InputError(f"{what} is not valid JSON: {exc.msg} at line {exc.lineno}, column {exc.colno}") from None
    if not isinstance(data, dict):
        raise InputError(f"{what} must hold a JSON object")
    base = data.pop("extends", None)
    if base is None:
        return what, data
    if not isinstance(base, str):
        raise InputError(f"{what}: 'extends' must name a scenario")
    if not Path(base).is_absolute() and base not in builtin_scenarios() and ref not in builtin_scenarios():
        base = str(Path(ref).parent / base)
    return what, _merge(_scenario_data(base, depth + 1)[1], data)


def _merge(base: dict, override: dict) -> dict:
    merged = dict(base)
    for key, value in override.items():
        merged[key] = _merge(base[key], value) if isinstance(value, dict) and isinstance(base.get(key), dict) else value
    return merged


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
