"""Loading scenario and feature-table files, with errors that name the bad field."""

from __future__ import annotations

import json
import os
import stat
import tempfile
import threading
from importlib import resources
from pathlib import Path
from typing import TypeVar

from pydantic import BaseModel, ValidationError

from tendril.core.feature_table import FeatureTable
from tendril.core.scenario import Scenario
from .errors import InputError, OutputError, describe_validation_error

Model = TypeVar("Model", bound=BaseModel)

# A scenario is a few KB; a bigger file is a mistake or an attack (a FIFO, /dev/zero)
# and is refused before it is read, let alone parsed.
MAX_SCENARIO_FILE_BYTES = 1_000_000
# A feature table lists every state: the largest lattice allowed (MAX_STATES) needs a few MB.
MAX_FEATURE_TABLE_BYTES = 32_000_000


def builtin_scenarios() -> list[str]:
    return sorted(p.name[:-5] for p in resources.files("tendril.scenarios").iterdir() if p.name.endswith(".json"))


def load_scenario(name_or_path: str | Path) -> Scenario:
    """For the command line: a built-in scenario by name (``planar``, ``spatial``, ...) or a local JSON file."""
    if str(name_or_path) in builtin_scenarios():
        return load_builtin_scenario(str(name_or_path))
    return load_scenario_file(Path(name_or_path))


def load_builtin_scenario(name: str) -> Scenario:
    """A built-in scenario by name; never a file, so a name from the network reads nothing else."""
    if name not in builtin_scenarios():
        raise InputError(f"no built-in scenario {name!r} (built-ins: {', '.join(builtin_scenarios())})")
    return _validated_scenario(*_builtin_data(name, depth=0))


def load_scenario_file(path: Path) -> Scenario:
    """A user's scenario file, read only if it is a regular file of at most MAX_SCENARIO_FILE_BYTES.

    A file may start from another scenario with ``"extends": "<name or file>"``
    and give only what differs: objects merge field by field, lists replace.
    """
    if not path.exists():
        raise InputError(f"no scenario {str(path)!r}: not a built-in ({', '.join(builtin_scenarios())}) nor a file")
    return _validated_scenario(*_file_data(path, depth=0))


def _validated_scenario(what: str, data: dict) -> Scenario:
    try:
        return Scenario.model_validate(data)
    except ValidationError as exc:
        raise InputError(f"{what} is invalid:{describe_validation_error(exc)}") from None


def _builtin_data(name: str, depth: int) -> tuple[str, dict]:
    """A built-in's JSON with its 'extends' merged in; a built-in extends only built-ins."""
    _check_depth(name, depth)
    what = f"built-in scenario {name!r}"
    data = _json_object(resources.files("tendril.scenarios").joinpath(f"{name}.json").read_text(), what)
    base = _extended(data, what)
    if base is None:
        return what, data
    if base not in builtin_scenarios():
        raise InputError(f"{what} extends {base!r}, which is not a built-in scenario")
    return what, _merge(_builtin_data(base, depth + 1)[1], data)


def _file_data(path: Path, depth: int) -> tuple[str, dict]:
    """A scenario file's JSON with its 'extends' (a built-in, or a file beside it) merged in."""
    _check_depth(str(path), depth)
    what = f"scenario file {path}"
    data = _json_object(read_user_file(path, "scenario file", MAX_SCENARIO_FILE_BYTES), what)
    base = _extended(data, what)
    if base is None:
        return what, data
    if base in builtin_scenarios():
        return what, _merge(_builtin_data(base, depth + 1)[1], data)
    base_path = Path(base) if Path(base).is_absolute() else path.parent / base
    if not base_path.exists():
        raise InputError(f"{what} extends {base!r}: not a built-in ({', '.join(builtin_scenarios())}) nor a file")
    return what, _merge(_file_data(base_path, depth + 1)[1], data)


def _check_depth(ref: str, depth: int) -> None:
    if depth > 8:
        raise InputError(f"scenario {ref!r}: 'extends' nests more than 8 deep (a cycle?)")


def _json_object(text: str, what: str) -> dict:
    data = _parse_json(text, what)
    if not isinstance(data, dict):
        raise InputError(f"{what} must hold a JSON object")
    return data


def _extended(data: dict, what: str) -> str | None:
    """The scenario ``data`` extends (taken out of it), or None."""
    base = data.pop("extends", None)
    if base is not None and not isinstance(base, str):
        raise InputError(f"{what}: 'extends' must name a scenario")
    return base


def _merge(base: dict, override: dict) -> dict:
    merged = dict(base)
    for key, value in override.items():
        merged[key] = _merge(base[key], value) if isinstance(value, dict) and isinstance(base.get(key), dict) else value
    return merged


def load_feature_table(path: str | Path) -> FeatureTable:
    path = Path(path)
    if not path.exists():
        raise InputError(f"feature table {path} does not exist")
    return parse_model(FeatureTable, read_user_file(path, "feature table", MAX_FEATURE_TABLE_BYTES),
                       f"feature table {path}")


def parse_model(model: type[Model], text: str, what: str) -> Model:
    data = _parse_json(text, what)
    try:
        return model.model_validate(data)
    except ValidationError as exc:
        raise InputError(f"{what} is invalid:{describe_validation_error(exc)}") from None


def _parse_json(text: str, what: str) -> object:
    try:
        return json.loads(text)
    except json.JSONDecodeError as exc:
        raise InputError(f"{what} is not valid JSON: {exc.msg} at line {exc.lineno}, column {exc.colno}") from None


def check_writable_dir(path: Path, what: str = "--out") -> Path:
    """``path`` as a folder this process can write into, made if missing: a command checks its
    output before any work, so that a typo costs nothing (OutputError says what is wrong)."""
    try:
        path.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryFile(dir=path):
            pass
    except OSError as exc:
        problem = "is not a folder" if isinstance(exc, (FileExistsError, NotADirectoryError)) else \
            f"cannot be written ({exc.strerror or exc})"
        raise OutputError(f"{what} {path} {problem}") from None
    return path


def check_writable_file(path: Path, what: str = "--out") -> Path:
    """``path`` as a file this process can write (its folder made if missing); see check_writable_dir."""
    if path.is_dir():
        raise OutputError(f"{what} {path} is a folder; give the file's name")
    check_writable_dir(path.parent if str(path.parent) else Path("."), f"{what}'s folder")
    return path


def write_new(path: Path, data: bytes, mode: int) -> None:
    """Write ``data`` to ``path`` through a file created with ``mode``, never wider at any moment.

    The temporary file is opened with O_EXCL and ``mode`` (so a private key is
    never readable by others, not even between creation and a chmod), then
    renamed over ``path``: a reader sees the old file or the new, never half.
    """
    fd, tmp = -1, ""
    for attempt in range(100):
        tmp = str(path.with_name(f".{path.name}.{os.getpid()}.{attempt}.tmp"))
        try:
            fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, mode)
            break
        except FileExistsError:
            continue
        except OSError as exc:
            raise InputError(f"cannot write {path}: {exc.strerror or exc}") from None
    else:
        raise InputError(f"cannot create a temporary file beside {path}")
    try:
        with os.fdopen(fd, "wb") as handle:
            handle.write(data)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def write_json(path: Path, data: object) -> None:
    """Write JSON atomically: a reader sees the old file or the new one, never half."""
    path.parent.mkdir(parents=True, exist_ok=True)
    # a name of its own per writer, so two threads writing one file never share a temporary
    tmp = path.with_name(f".{path.name}.{os.getpid()}.{threading.get_ident()}.tmp")
    tmp.write_text(json.dumps(data, indent=1) + "\n")
    tmp.replace(path)


def read_user_file(path: Path, what: str, max_bytes: int) -> str:
    """The text of a file a user named, if it is a regular file of at most ``max_bytes``.

    Checked with stat before reading and read with a bound, so a device, a FIFO
    or a file that grows while it is read is refused at once instead of filling memory.
    """
    try:
        info = path.stat()
        if not stat.S_ISREG(info.st_mode):
            raise InputError(f"{what} {path} is not a regular file")
        if info.st_size > max_bytes:
            raise InputError(f"{what} {path} has {info.st_size} bytes; at most {max_bytes} are read")
        with path.open("rb") as file:
            data = file.read(max_bytes + 1)
        if len(data) > max_bytes:
            raise InputError(f"{what} {path} has more than {max_bytes} bytes; at most {max_bytes} are read")
        return data.decode()
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"cannot read {what} {path}: {exc}") from None
