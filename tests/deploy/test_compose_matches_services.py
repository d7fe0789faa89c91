"""The compose file, the router config and the Dockerfile agree with the services' real code.

Every command is a real entry point, every TENDRIL_* variable a real setting of
the service that gets it, every port and host name the one the other side uses.
"""

import importlib
import json
import os
import re
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path
from urllib.parse import urlsplit

import pytest
import zenoh
from tests.helpers.compose import (
    DOCKERFILE,
    DOCKERIGNORE,
    REPO,
    ROUTER_CONFIG,
    TENDRIL_SERVICES,
    command_argv,
    environment,
    healthcheck_argv,
    load_compose,
    local_argv,
    port_mappings,
    volume_mounts,
)

from tendril.errors import InputError
from tendril.processes import free_port
from tendril.zenoh_config import open_session

# zenohd's options (zenohd/src/main.rs of eclipse-zenoh 1.x), for the router's command line
ZENOHD_OPTIONS = {"-c", "--config", "-l", "--listen", "-e", "--connect", "-i", "--id", "-P", "--plugin",
                  "--plugin-search-dir", "--no-timestamp", "--no-multicast-scouting", "--rest-http-port", "--cfg",
                  "--adminspace-permissions"}


# what the Dockerfile copies into the build stage: all the wheel is built from
COPIED = {"pyproject.toml", "README.md", "src", "services", "scenarios"}


@pytest.fixture(scope="module")
def compose():
    return load_compose({"TENDRIL_API_TOKEN": "a-test-token"})


def settings_class(service_name):
    module, name = TENDRIL_SERVICES[service_name].split(":")
    return getattr(importlib.import_module(module), name)


@pytest.mark.parametrize("service_name", sorted(TENDRIL_SERVICES))
def test_each_command_is_a_real_entry_point(compose, service_name):
    argv = command_argv(compose["services"][service_name])
    assert argv[0] == "tendril" and len(argv) >= 2
    done = subprocess.run(local_argv([*argv[:2], "--help"]), capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    for option in (arg.split("=")[0] for arg in argv[2:] if arg.startswith("--")):
        assert option in done.stdout, f"`{' '.join(argv[:2])}` has no option {option}"
    # the image installs the same command: pyproject's console script
    assert re.search(r'^tendril = "tendril\.cli:main"$', (REPO / "pyproject.toml").read_text(), re.MULTILINE)


@pytest.mark.parametrize("service_name", sorted(TENDRIL_SERVICES))
def test_every_variable_is_a_setting_of_its_service_and_loads(compose, service_name, monkeypatch, tmp_path):
    env = environment(compose["services"][service_name])
    cls = settings_class(service_name)
    prefix = cls.model_config["env_prefix"]
    for key in env:
        assert key.startswith(prefix), key
        assert key[len(prefix):].lower() in cls.model_fields, f"{key} is no setting of {cls.__name__}"
    # the values as compose passes them (defaults, empty link fields) are accepted
    for key in [k for k in os.environ if k.startswith(prefix)]:
        monkeypatch.delenv(key)
    for key, value in env.items():
        monkeypatch.setenv(key, value)
    settings = cls()
    if service_name == "robot_sim":
        assert settings.link().profile == "none" and settings.link().loss == 0.0
        assert len(settings.robots) == 1  # @hostname resolved to this host's id
    if service_name == "api":  # the token compose passes is the one the gateway then asks writes for
        from fastapi.testclient import TestClient

        from tendril.api.app import create_app

        assert settings.router_endpoint
        local = settings.model_copy(update={"db": tmp_path / "registry.db", "database_url": None})
        with TestClient(create_app(local)) as http:
            assert http.put("/aliases/planar/production", json={"policy_id": 1}).status_code == 401
            answer = http.put("/aliases/planar/production", json={"policy_id": 1},
                              headers={"Authorization": "Bearer a-test-token"})
            assert answer.status_code == 404, answer.text  # past the token check: no policy 1 yet


def test_a_bad_value_in_compose_would_be_refused_by_the_settings(compose, monkeypatch):
    # the loading above is a check: the same class refuses what compose must not pass
    from tendril.settings import load_settings

    monkeypatch.setenv("TENDRIL_LINK_PROFILE", "mars")
    with pytest.raises(InputError, match="unknown link profile"):
        load_settings()


def test_ports_and_host_names_agree_between_services(compose):
    services = compose["services"]
    api_env = environment(services["api"])
    api_port = int(api_env["TENDRIL_API_PORT"])
    assert api_port == settings_class("api")(**{"api_port": api_port}).api_port
    assert [p.target for p in port_mappings(services["api"])] == [api_port]
    assert api_env["TENDRIL_API_HOST"] == "0.0.0.0"  # loopback in a container is unreachable from outside it
    api_url = urlsplit(environment(services["learner"])["TENDRIL_API_URL"])
    assert (api_url.hostname, api_url.port) == ("api", api_port)

    router_port = _router_listen_port()
    assert [p.target for p in port_mappings(services["router"])] == [router_port]
    for name in TENDRIL_SERVICES:
        protocol, address = environment(services[name])["TENDRIL_ROUTER_ENDPOINT"].split("/", 1)
        host, port = address.rsplit(":", 1)
        assert (protocol, host, int(port)) == ("tls", "router", router_port), name


def test_the_router_gets_its_config_from_its_certificates_and_uses_real_zenohd_options(compose):
    router, certs = compose["services"]["router"], compose["services"]["certs"]
    argv = command_argv(router)
    assert {arg for arg in argv if arg.startswith("-")} <= ZENOHD_OPTIONS
    config_path = Path(argv[argv.index("-c") + 1])
    mounts = {target: (kind, source) for kind, source, target in volume_mounts(router)}
    assert mounts[str(config_path.parent)] == ("volume", "pki-router")
    # zenohd resolves the config's relative certificate paths from its working directory
    assert router["working_dir"] == str(config_path.parent)
    # the certs service writes that volume, from deploy/zenoh-router.json5 as the base
    certs_argv = command_argv(certs)
    base = certs_argv[certs_argv.index("--base") + 1]
    certs_mounts = {target: (kind, source) for kind, source, target in volume_mounts(certs)}
    assert certs_mounts[base] == ("bind", "./zenoh-router.json5")
    out = certs_argv[certs_argv.index("--out") + 1]
    assert certs_mounts[f"{out}/router"] == ("volume", "pki-router")


def test_the_certs_command_is_a_real_entry_point(compose):
    argv = command_argv(compose["services"]["certs"])
    done = subprocess.run(local_argv([*argv[:3], "--help"]), capture_output=True, text=True, timeout=60,
                          env={**os.environ, "COLUMNS": "200"})
    assert done.returncode == 0, done.stderr
    for option in (arg for arg in argv[3:] if arg.startswith("--")):
        assert option in done.stdout, f"`{' '.join(argv[:3])}` has no option {option}"


def test_the_router_config_is_zenoh_config_with_multicast_off():
    config = zenoh.Config.from_file(str(ROUTER_CONFIG))  # zenoh's own parser and schema: refuses unknown keys
    assert json.loads(config.get_json("mode")) == "router"
    assert json.loads(config.get_json("scouting/multicast/enabled")) is False
    assert json.loads(config.get_json("listen/endpoints")) == ["tls/[::]:7447"]
    assert json.loads(config.get_json("adminspace/permissions")) == {"read": True, "write": False}
    with pytest.raises(zenoh.ZError):
        zenoh.Config.from_json5(ROUTER_CONFIG.read_text().replace("scouting:", "scoutin:"))


def test_the_router_healthcheck_asks_the_rest_plugin_the_config_starts(compose):
    config = zenoh.Config.from_file(str(ROUTER_CONFIG))
    http = json.loads(config.get_json("plugins/rest/http_port"))
    host, port = http.rsplit(":", 1)
    assert host == "127.0.0.1"  # REST can put on any key: never reachable from the network
    argv = healthcheck_argv(compose["services"]["router"])
    url = urlsplit(argv[-1])
    assert argv[0] == "wget" and (url.hostname, url.port) == (host, int(port))
    # the REST plugin maps @/local to the router's own id; the admin space answers there
    assert url.path == "/@/local/router"


def test_a_router_opened_from_its_certificates_serves_clients_with_them_and_no_one_else(tmp_path):
    # zenohd reads the router's bundle, made by the certs service from
    # zenoh-router.json5; the Python router opens the same file (only the listen
    # port moved to loopback), and clients meet it with their own bundles
    from tendril.security.bundle import deployment
    from tendril.zenoh_config import zenoh_config

    configs = deployment(tmp_path / "pki", base=ROUTER_CONFIG)
    endpoint = f"tls/127.0.0.1:{free_port()}"
    router = zenoh.open(zenoh_config("router", listen=[endpoint], config_file=configs["router"]))
    gateway = open_session("client", connect=[endpoint], config_file=configs["gateway"], connect_timeout_s=5)
    try:
        assert json.loads(zenoh_config("router", config_file=configs["router"]).get_json(
            "access_control/default_permission")) == "deny"
        with pytest.raises(InputError, match="cannot connect"):
            open_session("client", connect=[endpoint.replace("tls/", "tcp/")], connect_timeout_s=2)
        with pytest.raises(InputError, match="cannot connect"):  # the certificate of another deployment
            open_session("client", connect=[endpoint], connect_timeout_s=2,
                         config_file=deployment(tmp_path / "other")["gateway"])
    finally:
        gateway.close()
        router.close()


def test_the_dockerfile_builds_one_non_root_image_for_cpu_rendering():
    text = DOCKERFILE.read_text()
    instructions = _instructions(text)
    froms = [arg for op, arg in instructions if op == "FROM"]
    assert all(f.startswith("${PYTHON_IMAGE}") for f in froms)
    assert re.search(r"^ARG PYTHON_IMAGE=python:3\.1[2-3]-slim-trixie$", text, re.MULTILINE)  # Debian 13: Mesa 25
    run = " ".join(arg for op, arg in instructions if op == "RUN")
    assert re.search(r"apt-get install .*mesa-vulkan-drivers", run) and "libvulkan1" in run
    # sapien's GUI OpenCV goes, the headless build owns cv2, and nothing brings the GUI build back
    assert "pip uninstall -y opencv-python " in run and "--force-reinstall" in run
    assert re.search(r"pip install --no-cache-dir --no-deps /tmp/tendril/wheels/tendril-\*\.whl", run)
    assert re.search(r'python -c "import [\w. ,]*\bcv2, sapien, zenoh;', run)  # checked at build time
    users = [arg for op, arg in instructions if op == "USER"]
    assert users and users[-1] not in ("root", "0")
    # no secret is baked in: no token, password or key in ENV, ARG or LABEL
    for op, arg in instructions:
        if op in ("ENV", "ARG", "LABEL"):
            assert not re.search(r"TOKEN|PASSWORD|SECRET|KEY", arg, re.IGNORECASE), arg


def test_the_build_context_sends_exactly_what_the_dockerfile_copies():
    copied = {src for op, arg in _instructions(DOCKERFILE.read_text()) if op == "COPY" and "--from" not in arg
              for src in arg.split()[:-1]}
    assert copied == COPIED
    patterns = [line.strip() for line in DOCKERIGNORE.read_text().splitlines() if line.strip() and line[0] != "#"]
    tracked = _tracked()
    sent = {path for path in tracked if _sent(path, patterns)}
    wanted = {path for path in tracked if path.split("/")[0] in copied}
    assert sent == wanted
    for private in ("deploy/.env", ".env", ".venv/bin/python", ".git/config", "tendril-registry.db",
                    "results/planar/policy.json", "src/tendril/__pycache__/cli.cpython-312.pyc"):
        assert not _sent(private, patterns), private


def test_the_wheel_the_image_installs_carries_the_package_data(tmp_path):
    # The image installs the project as a wheel built from what the Dockerfile
    # copies (and nothing else): the data files must be in it, not only in the source tree.
    # The files are git's, as in a clean clone, not whatever else (caches, other runs'
    # temporary files) comes and goes in the working tree meanwhile.
    source = tmp_path / "src"
    for path in _tracked(*sorted(COPIED)):
        if (REPO / path).is_file():
            (source / path).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(REPO / path, source / path)
    done = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w", str(tmp_path / "wheels"),
                           str(source)], capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    (wheel,) = (tmp_path / "wheels").glob("tendril-*.whl")
    names = set(zipfile.ZipFile(wheel).namelist())
    # every data file, where the package-dir mapping of pyproject.toml puts it
    data = {"scenarios/": "tendril/scenarios/", "services/api/web/": "tendril/api/web/",
            "src/tendril/experiments/": "tendril/experiments/"}
    needed = {wheel_dir + path.removeprefix(folder) for path in _tracked(*data) for folder, wheel_dir in data.items()
              if path.startswith(folder) and not path.endswith(".py")}
    assert "tendril/scenarios/features/planar-paper.json" in needed and "tendril/api/web/page.html" in needed
    assert needed and needed <= names, sorted(needed - names)
    # the Dockerfile's own build-time check names files that really are in the wheel
    checked = set(re.findall(r"'(tendril/[^']+)'", DOCKERFILE.read_text()))
    assert checked and checked <= names
    assert any(n.endswith("entry_points.txt") and "tendril" in n for n in names)


def _tracked(*paths):
    """The files git tracks (under ``paths``), relative to the repository root."""
    done = subprocess.run(["git", "ls-files", "-z", "--", *paths], cwd=REPO, capture_output=True, check=True)
    return [name for name in done.stdout.decode().split("\0") if name]


def _router_listen_port():
    endpoints = json.loads(zenoh.Config.from_file(str(ROUTER_CONFIG)).get_json("listen/endpoints"))
    return int(endpoints[0].rsplit(":", 1)[1])


def _instructions(text):
    """(OP, arguments) per Dockerfile instruction, continuation lines joined and comments dropped."""
    lines = [line for line in text.splitlines() if not line.lstrip().startswith("#")]
    joined = re.sub(r"\\\n", " ", "\n".join(lines))
    return [(m[1].upper(), m[2].strip()) for m in re.finditer(r"^\s*([A-Za-z]+)\s+(.*)$", joined, re.MULTILINE)]


def _sent(path, patterns):
    """Whether docker sends ``path`` in the build context: the last matching pattern wins, and a
    pattern that matches a parent folder matches what is inside it."""
    parts = Path(path).parts
    candidates = ["/".join(parts[: i + 1]) for i in range(len(parts))]
    included = True
    for pattern in patterns:
        negate = pattern.startswith("!")
        regex = _pattern_regex(pattern.lstrip("!"))
        if any(regex.fullmatch(c) for c in candidates):
            included = negate
    return included


def _pattern_regex(pattern):
    # Go filepath.Match plus docker's '**' (any number of folders)
    out = ""
    for token in re.split(r"(\*\*/|\*\*|\*|\?)", pattern.strip("/")):
        out += {"**/": "(.*/)?", "**": ".*", "*": "[^/]*", "?": "[^/]"}.get(token, re.escape(token))
    return re.compile(out)


def test_the_dockerignore_matcher_follows_docker():
    # the rules the check above relies on: last match wins, a folder's match covers its content
    patterns = ["*", "!src", "**/__pycache__", "**/*.pyc"]
    assert _sent("src/a/b.py", patterns) and not _sent("tests/x.py", patterns)
    assert not _sent("src/a/__pycache__/b.py", patterns) and not _sent("src/c.pyc", patterns)
    assert not _sent(".env", patterns) and not _sent("srcx/a.py", patterns)
    assert not _sent("src/a.py", ["!src", "*"])
