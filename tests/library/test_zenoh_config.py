"""One Zenoh configuration for every process: defaults, then the --zenoh-config file, then explicit endpoints."""

import json
import os
import subprocess
import sys

import pytest

from tendril.errors import InputError
from tendril.zenoh_config import (
    MAX_CONFIG_BYTES,
    config_document,
    document_endpoints,
    is_secured,
    zenoh_config,
)


def write(tmp_path, text: str):
    path = tmp_path / "zenoh.json5"
    path.write_text(text)
    return path


def test_defaults_are_a_loopback_client_without_multicast():
    document = config_document("client")
    assert document["mode"] == "client"
    assert document["connect"]["endpoints"] == ["tcp/127.0.0.1:7447"]
    assert document["scouting"]["multicast"]["enabled"] is False
    assert not is_secured(document)


def test_a_json5_file_is_merged_key_by_key_over_the_defaults(tmp_path):
    path = write(tmp_path, """{
      // comments and unquoted keys: JSON5
      connect: { endpoints: ["tls/127.0.0.1:7448"] },
      transport: { link: { tls: { enable_mtls: true } } },
      scouting: { gossip: { enabled: false } },
    }""")
    document = config_document("client", config_file=path)
    assert document["connect"]["endpoints"] == ["tls/127.0.0.1:7448"]
    assert document["scouting"]["multicast"]["enabled"] is False  # kept beside the file's gossip
    assert document["scouting"]["gossip"]["enabled"] is False
    zenoh_config("client", config_file=path)  # zenoh takes it
    assert document_endpoints(document) == ["tls/127.0.0.1:7448"]
    assert is_secured(document)


def test_explicit_endpoints_win_over_the_file_and_the_mode_is_the_process_own(tmp_path):
    path = write(tmp_path, '{mode: "router", connect: {endpoints: ["tls/127.0.0.1:7448"]}}')
    assert document_endpoints(config_document("client", connect=["tcp/127.0.0.1:9000"], config_file=path)) \
        == ["tcp/127.0.0.1:9000"]
    assert config_document("client", config_file=path)["mode"] == "client"
    assert document_endpoints(config_document("router", listen=["tcp/127.0.0.1:9001"])) == ["tcp/127.0.0.1:9001"]


@pytest.mark.parametrize("text, message", [
    ("{connect: ", "not JSON5"),
    ("[1, 2]", "top level must be an object"),
    ('{"no_such_section": 1}', "zenoh refuses it"),
    ('{"connect": 5}', "'connect' must be an object"),
    ('{transport: {link: "x"}}', "zenoh refuses it"),
])
def test_a_bad_file_is_one_clear_error(tmp_path, text, message):
    with pytest.raises(InputError, match=message):
        zenoh_config("client", config_file=write(tmp_path, text))


def test_huge_special_and_missing_files_are_refused_before_parsing(tmp_path):
    fifo = tmp_path / "fifo"
    os.mkfifo(fifo)
    with pytest.raises(InputError, match="not a regular file"):  # at once: nobody writes to it
        config_document("client", config_file=fifo)
    big = tmp_path / "big.json5"
    big.write_bytes(b" " * (MAX_CONFIG_BYTES + 1))
    with pytest.raises(InputError, match="at most"):
        config_document("client", config_file=big)
    with pytest.raises(InputError, match="not a regular file"):
        config_document("client", config_file="/dev/zero")
    with pytest.raises(InputError, match="cannot read"):
        config_document("client", config_file=tmp_path / "missing.json5")


def test_every_zenoh_command_takes_the_option():
    commands = [["router"], ["sim"], ["learner"], ["train"], ["api"], ["deploy"], ["health", "sim"],
                ["health", "learner"], ["experiment", "planar"], ["experiment", "spatial"],
                ["experiment", "sweep-alpha"], ["experiment", "sweep-beta"]]
    for command in commands:
        text = subprocess.run([sys.executable, "-m", "tendril", *command, "--help"], capture_output=True,
                              text=True, env={"COLUMNS": "200", "PATH": ""}).stdout
        assert "--zenoh-config" in text and "TENDRIL_ZENOH_CONFIG" in text, command


def test_a_router_without_security_says_so_once(tmp_path):
    from tendril.processes import ProcessGroup, free_port, tendril_command

    with ProcessGroup() as group:
        router = group.start("router", tendril_command("router", "--listen", f"tcp/127.0.0.1:{free_port()}"),
                             ready="ready", timeout_s=30)
        warnings = [line for line in router.lines if "anyone who reaches it controls the robots" in line]
    assert len(warnings) == 1


def test_the_environment_names_the_file_too(tmp_path):
    path = write(tmp_path, json.dumps({"connect": {"endpoints": ["tcp/127.0.0.1:1"]}}))
    result = subprocess.run([sys.executable, "-m", "tendril", "health", "learner", "--timeout", "0.5"],
                            capture_output=True, text=True, env={"TENDRIL_ZENOH_CONFIG": str(path), "PATH": ""})
    assert result.returncode == 3  # the router it names does not answer
    assert "tcp/127.0.0.1:1" in result.stderr


def test_relative_certificate_paths_are_taken_from_the_file_folder(tmp_path):
    folder = tmp_path / "certs"
    folder.mkdir()
    path = folder / "zenoh.json5"
    path.write_text('{transport: {link: {tls: {root_ca_certificate: "ca.crt", connect_certificate: "/abs/x.crt",'
                    ' enable_mtls: true}}}}')
    tls = config_document("client", config_file=path)["transport"]["link"]["tls"]
    assert tls["root_ca_certificate"] == str(folder / "ca.crt")
    assert tls["connect_certificate"] == "/abs/x.crt"
    assert tls["enable_mtls"] is True


def test_a_certificate_never_travels_over_cleartext(tmp_path):
    path = write(tmp_path, '{transport: {link: {tls: {connect_certificate: "me.crt", enable_mtls: true}}}}')
    assert config_document("client", config_file=path)["connect"]["endpoints"] == ["tls/127.0.0.1:7447"]
    with pytest.raises(InputError, match="would connect in clear"):
        config_document("client", connect=["tcp/127.0.0.1:7447"], config_file=path)
    router = write(tmp_path, '{transport: {link: {tls: {listen_certificate: "r.crt"}}}, listen: {endpoints: ["tcp/[::]:1"]}}')
    with pytest.raises(InputError, match="would listen in clear"):
        config_document("router", config_file=router)
