"""deploy/docker-compose.yml as docker compose would read it, for tests that have no Docker engine.

Only what the tests need of compose: its variable interpolation, the services'
commands, environments, ports and volumes, and the mapping of a service to a
plain process on this machine (service host names become 127.0.0.1, ports
become free ones, volume paths become temporary folders).
"""

from __future__ import annotations

import re
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

REPO = Path(__file__).resolve().parents[2]
DEPLOY = REPO / "deploy"
COMPOSE_FILE = DEPLOY / "docker-compose.yml"
ENV_EXAMPLE = DEPLOY / ".env.example"
DOCKERFILE = DEPLOY / "Dockerfile"
ROUTER_CONFIG = DEPLOY / "zenoh-router.json5"
DOCKERIGNORE = REPO / ".dockerignore"

# The services built from deploy/Dockerfile and the settings class each one reads.
TENDRIL_SERVICES = {"robot_sim": "tendril.settings:Settings", "learner": "tendril.settings:Settings",
                    "api": "tendril.api.settings:ApiSettings"}

# ${NAME}, ${NAME:-default}, ${NAME-default}, ${NAME:?error}, ${NAME?error}, ${NAME:+alt}, ${NAME+alt}, $NAME, $$
_VARIABLE = re.compile(
    r"\$(?:(?P<escaped>\$)"
    r"|\{(?P<braced>[A-Za-z_][A-Za-z0-9_]*)(?:(?P<op>:?[-?+])(?P<arg>[^}]*))?\}"
    r"|(?P<plain>[A-Za-z_][A-Za-z0-9_]*))"
)


class MissingVariable(ValueError):
    """A ${NAME:?message} whose variable is unset (or empty): compose refuses the file."""


def interpolate(text: str, env: dict[str, str]) -> str:
    """``text`` with compose's variable syntax replaced from ``env``."""

    def replace(match: re.Match[str]) -> str:
        if match["escaped"]:
            return "$"
        name = match["braced"] or match["plain"]
        value, op, arg = env.get(name), match["op"], match["arg"] or ""
        unset_or_empty = value is None or (op is not None and op.startswith(":") and value == "")
        if op in (":-", "-"):
            return arg if unset_or_empty else value
        if op in (":?", "?"):
            if unset_or_empty:
                raise MissingVariable(f"{name}: {arg}")
            return value
        if op in (":+", "+"):
            return "" if unset_or_empty else arg
        return value or ""

    return _VARIABLE.sub(replace, text)


def variables(text: str) -> set[str]:
    """The names of the variables a compose file (or any text in its syntax) uses."""
    return {m["braced"] or m["plain"] for m in _VARIABLE.finditer(text) if not m["escaped"]}


def _interpolate_tree(node: Any, env: dict[str, str]) -> Any:
    if isinstance(node, str):
        return interpolate(node, env)
    if isinstance(node, list):
        return [_interpolate_tree(item, env) for item in node]
    if isinstance(node, dict):
        return {key: _interpolate_tree(value, env) for key, value in node.items()}
    return node


def raw_compose() -> dict[str, Any]:
    """The YAML as written (anchors and merge keys resolved, variables not)."""
    return yaml.safe_load(COMPOSE_FILE.read_text())


def load_compose(env: dict[str, str]) -> dict[str, Any]:
    """The file after interpolation with ``env`` (in place of the shell and deploy/.env)."""
    return _interpolate_tree(raw_compose(), env)


def command_argv(service: dict[str, Any]) -> list[str]:
    command = service["command"]
    return command.split() if isinstance(command, str) else list(command)


def environment(service: dict[str, Any]) -> dict[str, str]:
    env = service.get("environment") or {}
    if isinstance(env, list):  # the KEY=VALUE list form
        env = dict(item.split("=", 1) for item in env)
    return {key: "" if value is None else str(value) for key, value in env.items()}


def healthcheck_argv(service: dict[str, Any]) -> list[str]:
    """The healthcheck's exec argv (CMD form), or a shell line for CMD-SHELL."""
    test = service["healthcheck"]["test"]
    if isinstance(test, str):
        return ["/bin/sh", "-c", test]
    if test[0] == "CMD":
        return list(test[1:])
    if test[0] == "CMD-SHELL":
        return ["/bin/sh", "-c", " ".join(test[1:])]
    raise ValueError(f"healthcheck test {test[0]!r} runs nothing")


@dataclass(frozen=True)
class PortMapping:
    host_ip: str | None
    published: int
    target: int


def port_mappings(service: dict[str, Any]) -> list[PortMapping]:
    """``ports`` in its short form, [[IP:]PUBLISHED:]TARGET (after interpolation)."""
    found = []
    for entry in service.get("ports", []):
        parts = str(entry).split("/")[0].rsplit(":", 2)
        if len(parts) == 1:
            found.append(PortMapping(None, int(parts[0]), int(parts[0])))
        elif len(parts) == 2:
            found.append(PortMapping(None, int(parts[0]), int(parts[1])))
        else:
            found.append(PortMapping(parts[0], int(parts[1]), int(parts[2])))
    return found


def volume_mounts(service: dict[str, Any]) -> list[tuple[str, str, str]]:
    """(type, source, target) of each volume, short or long syntax."""
    mounts = []
    for entry in service.get("volumes", []):
        if isinstance(entry, dict):
            mounts.append((entry["type"], entry["source"], entry["target"]))
        else:
            source, target = entry.split(":")[:2]
            kind = "bind" if source.startswith((".", "/", "~")) else "volume"
            mounts.append((kind, source, target))
    return mounts


@dataclass
class LocalMapping:
    """How the compose services become processes here: host names, ports and volume paths."""

    ports: dict[str, tuple[int, int]]  # service -> (its port in the container, the free port used here)
    volume_dirs: dict[str, Path]  # named volume -> folder standing in for it
    compose: dict[str, Any] = field(repr=False, default_factory=dict)

    def value(self, text: str) -> str:
        # tcp/router:7447 and http://api:8000 name a service by its host name
        for name, (target, local) in self.ports.items():
            text = re.sub(rf"(?<=/){re.escape(name)}:{target}\b", f"127.0.0.1:{local}", text)
        return text

    def env(self, service_name: str) -> dict[str, str]:
        service = self.compose["services"][service_name]
        env = {key: self.value(value) for key, value in environment(service).items()}
        for kind, source, target in volume_mounts(service):
            if kind == "volume":
                env = {key: value.replace(target, str(self.volume_dirs[source])) for key, value in env.items()}
        if service_name == "api":
            # the gateway listens on loopback only here, on its stand-in port
            env["TENDRIL_API_HOST"] = "127.0.0.1"
            env["TENDRIL_API_PORT"] = str(self.ports["api"][1])
        return env


def local_argv(argv: list[str]) -> list[str]:
    """A container's argv run with this interpreter: `tendril ...` and `python ...`."""
    if argv[0] == "tendril":
        return [sys.executable, "-m", "tendril", *argv[1:]]
    if argv[0] == "python":
        return [sys.executable, *argv[1:]]
    return argv
