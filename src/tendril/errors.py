"""The one error type for bad input from users (the CLI prints it, never a traceback), and the
one way to put a validation error into words."""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from typing import Any

from pydantic import ValidationError


class InputError(ValueError):
    """Bad input (a file, a flag, a payload) described in words a user can act on."""

    exit_code = 2  # what `tendril` exits with: a user can tell the kinds of failure apart in a script


class Unreachable(InputError):
    """A router, robot or gateway the command needs does not answer."""

    exit_code = 3


class OutputError(InputError):
    """A path the command must write cannot be written (checked before any work where possible)."""

    exit_code = 4


def describe_problem(err: Mapping[str, Any], default_where: str | None = "(top level)",
                     name: Callable[[str], str] | None = None) -> str:
    """One pydantic (or FastAPI request) error as 'where: message'.

    ``name`` renames a location (settings name their environment variables);
    pydantic's "Value error, " before our own validators' messages says nothing
    and goes; an unparsable JSON body says why.
    """
    where = ".".join(str(part) for part in err.get("loc", ()))
    where = (name(where) if name else where) if where else default_where
    message = err.get("msg", "invalid")
    if err.get("type") == "value_error":
        message = message.removeprefix("Value error, ")
    reason = (err.get("ctx") or {}).get("error") if err.get("type") == "json_invalid" else None
    message += f" ({reason})" if reason else ""
    return f"{where}: {message}" if where else message


def describe_problems(errors: Sequence[Mapping[str, Any]], limit: int | None = None, **how: Any) -> list[str]:
    """Each error described (see describe_problem); past ``limit``, a count of the rest."""
    shown = errors if limit is None else errors[:limit]
    problems = [describe_problem(err, **how) for err in shown]
    if len(errors) > len(shown):
        problems.append(f"... and {len(errors) - len(shown)} more")
    return problems


def describe_briefly(exc: ValidationError) -> str:
    """A validation error on one line: 'field: message; field: message' (for logs and wire replies)."""
    return "; ".join(describe_problems(exc.errors(), default_where=None))


def problem_lines(exc: ValidationError, **how: Any) -> str:
    """A validation error as an indented list, one problem per line, for "...:" to precede."""
    return "".join(f"\n  - {p}" for p in describe_problems(exc.errors(), **how))


def describe_validation_error(exc: ValidationError) -> str:
    """What follows "... is invalid:": one problem on the same line, several one per line."""
    problems = describe_problems(exc.errors())
    return f" {problems[0]}" if len(problems) == 1 else problem_lines(exc)
