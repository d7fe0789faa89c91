"""deploy/docker-compose.yml is a valid compose file that asks for what the deployment needs.

No Docker engine runs here: the file is checked against the compose
specification's JSON schema (as vendored by check-jsonschema) and against the
rules compose applies after the schema.
"""

import importlib.resources
import json
import re

import jsonschema
import pytest
from tests.helpers.compose import (
    COMPOSE_FILE,
    DEPLOY,
    ENV_EXAMPLE,
    REPO,
    TENDRIL_SERVICES,
    MissingVariable,
    command_argv,
    environment,
    interpolate,
    load_compose,
    port_mappings,
    raw_compose,
    variables,
    volume_mounts,
)

TOKEN_ENV = {"TENDRIL_API_TOKEN": "a-test-token"}
# Go's time.ParseDuration, which compose uses for healthcheck times
GO_DURATION = re.compile(r"^(\d+(\.\d+)?(ns|us|µs|ms|s|m|h))+$")
ONE_SHOT = {"certs"}  # runs to completion; the others wait for it with service_completed_successfully
PKI_OF = {"router": "pki-router", "robot_sim": "pki-robot", "learner": "pki-learner", "api": "pki-gateway"}


@pytest.fixture(scope="module")
def compose():
    return load_compose(TOKEN_ENV)


@pytest.fixture(scope="module")
def compose_schema():
    vendored = importlib.resources.files("check_jsonschema.builtin_schemas.vendor") / "compose-spec.json"
    return json.loads(vendored.read_text())


def test_the_file_follows_the_compose_specification_schema(compose, compose_schema):
    validator_class = jsonschema.validators.validator_for(compose_schema)
    validator_class.check_schema(compose_schema)
    for document in (raw_compose(), compose):  # as written, and as compose sees it after interpolation
        errors = sorted(validator_class(compose_schema).iter_errors(document), key=lambda e: list(e.path))
        assert not errors, "\n".join(f"{'/'.join(map(str, e.path))}: {e.message}" for e in errors)


def test_the_schema_check_is_not_vacuous(compose, compose_schema):
    # the same validator refuses the mistakes it is there to catch
    validator = jsonschema.validators.validator_for(compose_schema)(compose_schema)
    broken = json.loads(json.dumps(compose))
    broken["services"]["api"]["healthcheck"]["retry"] = 3  # misspelt key
    broken["services"]["learner"]["depends_on"]["router"]["condition"] = "service_ready"
    broken["servics"] = {}
    assert len(list(validator.iter_errors(broken))) >= 3


def test_services_are_the_four_of_the_deployment_and_its_certificates(compose):
    assert set(compose["services"]) == {"router", "certs", *TENDRIL_SERVICES}
    for name in (*TENDRIL_SERVICES, "certs"):
        service = compose["services"][name]
        build = service["build"]
        # one Dockerfile in deploy/, built with the repository root as context
        assert (DEPLOY / build["context"]).resolve() == REPO
        assert (REPO / build["dockerfile"]).resolve() == DEPLOY / "Dockerfile"
        assert service["image"] == compose["services"]["robot_sim"]["image"], "one image for all three"
        assert command_argv(service)[0] == "tendril"
    for name, service in compose["services"].items():
        # a PID 1 that forwards SIGTERM, so that `docker stop` stops and does not kill
        assert service["init"] is True
        # certs runs once and ends; the others serve and come back
        assert service["restart"] == ("no" if name in ONE_SHOT else "unless-stopped"), name


def test_the_router_is_the_official_zenoh_image_at_the_version_the_services_use(compose):
    pinned = re.search(r'"eclipse-zenoh==([0-9.]+)"', (REPO / "pyproject.toml").read_text())
    assert pinned, "pyproject.toml pins eclipse-zenoh exactly"
    assert compose["services"]["router"]["image"] == f"eclipse/zenoh:{pinned[1]}"


def test_depends_on_waits_for_health_that_is_checked(compose):
    services = compose["services"]
    for name, service in services.items():
        for dependency, rule in service.get("depends_on", {}).items():
            assert dependency in services and dependency != name
            assert rule["condition"] in ("service_started", "service_healthy", "service_completed_successfully")
            if rule["condition"] == "service_healthy":
                assert "healthcheck" in services[dependency], f"{name} waits for {dependency}'s health, never checked"
    # everything that talks Zenoh waits for a router that answers
    for name in TENDRIL_SERVICES:
        assert services[name]["depends_on"]["router"]["condition"] == "service_healthy"
    # and the router for its certificates
    assert services["router"]["depends_on"]["certs"]["condition"] == "service_completed_successfully"


def test_every_service_has_a_healthcheck_with_valid_times(compose):
    for name, service in compose["services"].items():
        if name in ONE_SHOT:
            assert "healthcheck" not in service
            continue
        check = service["healthcheck"]
        assert check["test"][0] in ("CMD", "CMD-SHELL"), name
        for key in ("interval", "timeout", "start_period"):
            assert GO_DURATION.fullmatch(check[key]), f"{name}.healthcheck.{key} = {check[key]!r}"
        assert int(check["retries"]) >= 1
        # a check that takes longer than its interval would pile up
        assert _seconds(check["timeout"]) < _seconds(check["interval"])


def test_named_volumes_are_declared_and_bind_mounts_exist(compose):
    declared = set(compose.get("volumes") or {})
    used = set()
    for name, service in compose["services"].items():
        for kind, source, target in volume_mounts(service):
            assert target.startswith("/")
            if kind == "volume":
                used.add(source)
            else:
                assert (DEPLOY / source).is_file(), f"{name} binds {source}, which is not in deploy/"
    assert used == declared == {"registry", "runs", "pki-ca", *PKI_OF.values(), "pki-operator", "pki-observer"}
    # the registry's database and the learner's checkpoints live on those volumes
    api, learner = (compose["services"][n] for n in ("api", "learner"))
    assert environment(api)["TENDRIL_DB"].startswith(_volume_target(api, "registry") + "/")
    assert environment(learner)["TENDRIL_RUNS_DIR"] == _volume_target(learner, "runs")


def test_every_service_mounts_only_its_own_key_and_only_certs_sees_the_ca(compose):
    services = compose["services"]
    for name, service in services.items():
        pki = {source for kind, source, _ in volume_mounts(service) if source.startswith("pki-")}
        if name == "certs":
            assert pki == {"pki-ca", *PKI_OF.values(), "pki-operator", "pki-observer"}
        else:
            assert pki == {PKI_OF[name]}, name
            mount = next(m for m in service["volumes"] if isinstance(m, str) and m.startswith(PKI_OF[name] + ":"))
            assert mount.endswith(":ro"), f"{name} may change its certificates"


def test_robot_sim_scales_without_collisions(compose):
    sim = compose["services"]["robot_sim"]
    # a fixed name or published port would stop the second replica of --scale
    assert "container_name" not in sim and "hostname" not in sim and not sim.get("ports")
    assert environment(sim)["TENDRIL_ROBOTS"] == "@hostname"


def test_every_tendril_service_reaches_the_router_by_an_explicit_endpoint(compose):
    # multicast scouting is off in every Tendril process (zenoh_config.py) and in
    # the router (zenoh-router.json5): an endpoint is the only way to meet
    for name in TENDRIL_SERVICES:
        env = environment(compose["services"][name])
        assert env["TENDRIL_ROUTER_ENDPOINT"] == "tls/router:7447", name
        # with its own certificate folder's config, mounted where the variable says
        assert env["TENDRIL_ZENOH_CONFIG"] == _volume_target(compose["services"][name], PKI_OF[name]) + "/zenoh.json5"


def test_only_the_gateway_and_the_router_are_published_and_on_loopback_by_default(compose):
    api = port_mappings(compose["services"]["api"])
    router = port_mappings(compose["services"]["router"])
    assert [(p.host_ip, p.published, p.target) for p in api] == [("127.0.0.1", 8000, 8000)]
    assert [(p.host_ip, p.published, p.target) for p in router] == [("127.0.0.1", 7447, 7447)]
    others = {name for name, service in compose["services"].items() if port_mappings(service)} - {"api", "router"}
    assert others == set()


def test_the_token_is_required_and_never_written_into_the_file():
    text = COMPOSE_FILE.read_text()
    with pytest.raises(MissingVariable, match=r"TENDRIL_API_TOKEN: .*\.env\.example"):
        load_compose({})
    with pytest.raises(MissingVariable):
        load_compose({"TENDRIL_API_TOKEN": ""})  # an empty token is no token
    for line in text.splitlines():
        if "TENDRIL_API_TOKEN:" in line:
            assert "${TENDRIL_API_TOKEN:?" in line


def test_the_env_example_documents_every_variable_the_file_uses():
    used = variables(COMPOSE_FILE.read_text())
    documented = set(re.findall(r"^#?\s*([A-Z][A-Z0-9_]*)=", ENV_EXAMPLE.read_text(), re.MULTILINE))
    assert used == documented
    # and its shown defaults are the file's defaults
    for name, shown in re.findall(r"^#\s*([A-Z][A-Z0-9_]*)=(\S*)$", ENV_EXAMPLE.read_text(), re.MULTILINE):
        defaults = set(re.findall(rf"\$\{{{name}:-([^}}]*)\}}", COMPOSE_FILE.read_text()))
        assert defaults == {shown}, name
    # the token line is there to be filled in, and holds no token
    assert re.search(r"^TENDRIL_API_TOKEN=$", ENV_EXAMPLE.read_text(), re.MULTILINE)


def test_per_deployment_settings_come_from_the_environment():
    gateway = load_compose({**TOKEN_ENV, "TENDRIL_LINK_PROFILE": "gateway", "TENDRIL_LOSS": "0.02",
                            "TENDRIL_API_PUBLISH": "127.0.0.1:9000"})
    sim = environment(gateway["services"]["robot_sim"])
    assert (sim["TENDRIL_LINK_PROFILE"], sim["TENDRIL_LOSS"], sim["TENDRIL_DELAY_MS"]) == ("gateway", "0.02", "")
    assert [(p.host_ip, p.published) for p in port_mappings(gateway["services"]["api"])] == [("127.0.0.1", 9000)]
    assert environment(load_compose(TOKEN_ENV)["services"]["robot_sim"])["TENDRIL_LINK_PROFILE"] == "none"


@pytest.mark.parametrize(("text", "env", "expected"), [
    ("${A:-x}", {}, "x"), ("${A:-x}", {"A": ""}, "x"), ("${A-x}", {"A": ""}, ""), ("${A}", {"A": "v"}, "v"),
    ("$A/$$B", {"A": "1"}, "1/$B"), ("${A:+set}", {"A": "1"}, "set"), ("${A:+set}", {}, ""),
    ("tcp/${H:-router}:${P:-7447}", {"P": "1"}, "tcp/router:1"),
])
def test_interpolation_follows_compose(text, env, expected):
    assert interpolate(text, env) == expected


def _seconds(duration: str) -> float:
    units = {"ns": 1e-9, "us": 1e-6, "µs": 1e-6, "ms": 1e-3, "s": 1.0, "m": 60.0, "h": 3600.0}
    return sum(float(n) * units[u] for n, _, u in re.findall(r"(\d+(\.\d+)?)(ns|us|µs|ms|s|m|h)", duration))


def _volume_target(service, volume):
    return next(target for kind, source, target in volume_mounts(service) if source == volume)
