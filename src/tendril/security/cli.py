"""`tendril certs init|issue|acl|config`: a CA, certificates per identity, the router's ACL, Zenoh files.

A deployment, step by step::

    tendril certs init  --out certs
    tendril certs issue --out certs --role router --name main --san router
    tendril certs issue --out certs --role robot --name tendril-1
    tendril certs issue --out certs --role learner --name l1
    tendril certs acl   --dir certs --out certs/acl.json5
    tendril certs config --dir certs --identity router:main --acl --out certs/router.json5
    tendril certs config --dir certs --identity robot:tendril-1 --out certs/robot-tendril-1.json5

The files written by ``config`` are for ``--zenoh-config`` (TENDRIL_ZENOH_CONFIG).
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

certs_app = typer.Typer(no_args_is_help=True, help="Certificates and access control for Zenoh over mTLS.")


def register(app: typer.Typer) -> None:
    app.add_typer(certs_app, name="certs")


@certs_app.command("init")
def init(
    out: Annotated[Path, typer.Option("--out", help="directory for ca.crt and ca.key")],
    force: Annotated[bool, typer.Option(
        "--force", help="replace an existing CA (its certificates stop being trusted)")] = False,
    days: Annotated[int, typer.Option("--days", help="validity of the CA in days")] = 3650,
) -> None:
    """Create a certificate authority: ca.crt (public) and ca.key (0600, keep it off the robots)."""
    from .certs import init_ca

    cert = init_ca(out, force=force, days=days)
    print(f"CA written: {cert} and {cert.with_name('ca.key')}")


@certs_app.command("issue")
def issue(
    role: Annotated[str, typer.Option("--role", help="router, robot, learner, gateway, operator or observer")],
    name: Annotated[str, typer.Option("--name", help="the identity's id, e.g. the robot id tendril-1")],
    out: Annotated[Path, typer.Option("--out", help="directory for ROLE-NAME.crt/.key and identities.json")],
    ca: Annotated[Path | None, typer.Option("--ca", help="directory of the CA; default --out")] = None,
    san: Annotated[list[str] | None, typer.Option(
        "--san", help="extra DNS name or IP (repeatable), e.g. router")] = None,
    force: Annotated[bool, typer.Option("--force", help="replace an identity issued before")] = False,
    days: Annotated[int, typer.Option("--days", help="validity in days (at most the CA's)")] = 730,
) -> None:
    """Issue a certificate whose common name is ROLE:NAME, signed by the CA."""
    from .certs import issue as issue_identity

    identity = issue_identity(out, role, name, san or (), ca_dir=ca, force=force, days=days)
    print(f"issued {identity.common_name}: {identity.cert} and {identity.key}")


@certs_app.command("acl")
def acl(
    out: Annotated[Path, typer.Option("--out", help="file to write, e.g. acl.json5")],
    directory: Annotated[Path | None, typer.Option(
        "--dir", help="directory of identities.json; default --out's folder")] = None,
) -> None:
    """Write the router's access_control section (JSON, valid JSON5) for every identity issued."""
    from .acl import access_control
    from .certs import identities, write_zenoh_config

    found = identities(directory if directory is not None else out.parent)
    fragment = access_control(found)
    write_zenoh_config(out, fragment)
    section = fragment["access_control"]
    print(f"access control written: {out} (subjects: {len(section['subjects'])}, rules: {len(section['rules'])},"
          " default deny)")


@certs_app.command("config")
def config(
    identity: Annotated[str, typer.Option("--identity", help="ROLE:NAME of an issued identity, e.g. robot:tendril-1")],
    out: Annotated[Path, typer.Option("--out", help="Zenoh JSON5 file to write (mode 0600)")],
    directory: Annotated[Path, typer.Option("--dir", help="directory of the certificates")] = Path("."),
    with_acl: Annotated[bool, typer.Option(
        "--acl", help="add the access control of every identity (router only)")] = False,
    files_at: Annotated[Path | None, typer.Option(
        "--files-at", help="where the process reading the file sees --dir, e.g. a container's /certs")] = None,
) -> None:
    """Write a Zenoh file with this identity's TLS block: listening for a router, connecting otherwise."""
    from tendril.errors import InputError
    from tendril.zenoh_config import merge
    from .acl import router_access_control
    from .certs import identities, parse_common_name, tls_config, verify, write_zenoh_config

    role, _ = parse_common_name(identity)
    issued = {i.common_name: i for i in identities(directory)}
    if identity not in issued:
        raise InputError(f"{identity} is not issued in {directory}; issued: {', '.join(issued) or 'none'}")
    acl = router_access_control(role, issued.values()) if with_acl else {}
    verify(directory, issued[identity])  # refuse to write a file naming an expired or foreign certificate
    config = merge(tls_config(files_at if files_at is not None else directory, identity, listen=role == "router"), acl)
    write_zenoh_config(out, config)
    print(f"zenoh config written: {out} ({identity}{', with access control' if with_acl else ''})")


@certs_app.command("bundle")
def bundle_command(
    directory: Annotated[Path, typer.Option("--dir", help="directory of the CA and the issued identities")],
    identity: Annotated[str, typer.Option("--identity", help="ROLE:NAME, issued here first if it is not yet")],
    out: Annotated[Path, typer.Option("--out", help="folder for ca.crt, the certificate, the key and zenoh.json5")],
    san: Annotated[list[str] | None, typer.Option("--san", help="extra DNS name or IP when issuing")] = None,
    with_acl: Annotated[bool, typer.Option("--acl", help="add the access control (router only)")] = False,
    base: Annotated[Path | None, typer.Option("--base", help="Zenoh file merged under the result")] = None,
) -> None:
    """Write one identity's self-contained folder: mount it anywhere, point --zenoh-config at its zenoh.json5."""
    from .bundle import bundle

    print(f"bundle written: {bundle(directory, identity, out, sans=san or (), acl=with_acl, base=base)}")


@certs_app.command("deployment")
def deployment_command(
    out: Annotated[Path, typer.Option("--out", help="folder for ca/ and one bundle folder per identity")],
    router_san: Annotated[list[str] | None, typer.Option(
        "--router-san", help="DNS name or IP clients reach the router by (repeatable); default router")] = None,
    learner: Annotated[list[str] | None, typer.Option("--learner", help="learner id (repeatable); default learner-1")] = None,
    robot: Annotated[list[str] | None, typer.Option(
        "--robot", help="robot id (repeatable); default '*', one fleet certificate for robots named at run time")] = None,
    base: Annotated[Path | None, typer.Option("--base", help="the router's own Zenoh file, merged under its bundle")] = None,
) -> None:
    """Make (once) a CA and the bundles of a whole deployment: router, robots, learners, gateway, operator, observer."""
    from .bundle import deployment

    written = deployment(out, router_sans=router_san or ("router",), learners=learner or ("learner-1",),
                         robots=robot or ("*",), base=base)
    print(f"deployment certificates in {out}: {', '.join(sorted(written))}")
