"""Bringing a registry to the newest schema when the gateway opens it: Alembic, in one transaction.

The migrations ship inside the package (``migrations/``), so a wheel or the container image
carries them and an operator never runs ``alembic``. A SQLite file written before Alembic
carries its schema in ``PRAGMA user_version`` (1 to 3): it is stamped with the matching
revision, then upgraded like any other. Alembic-era SQLite files get user_version
``SCHEMA_VERSION``, which the gateways before Alembic refuse ("has registry schema 4"), so an
older gateway never writes a newer file. A database newer than this code is refused.
"""

from __future__ import annotations

from pathlib import Path

from alembic import command
from alembic.config import Config
from alembic.runtime.migration import MigrationContext
from alembic.script import ScriptDirectory
from alembic.util import CommandError
from sqlalchemy import Connection, func, inspect, select

from tendril.errors import InputError

MIGRATIONS = Path(__file__).with_name("migrations")
SCHEMA_VERSION = 4  # PRAGMA user_version of every SQLite registry from the first Alembic revision on
# The revision that matches each user_version of the hand-written migrations before Alembic.
LEGACY_REVISIONS = {1: "0001", 2: "0002", 3: "0003"}
MIGRATION_LOCK = 0x7E6D_0001  # PostgreSQL advisory lock: two gateways starting at once migrate one after the other


def migrate(conn: Connection, shown_url: str) -> None:
    """Upgrade the database behind ``conn`` (inside its transaction) to the newest revision."""
    if conn.dialect.name == "postgresql":
        conn.execute(select(func.pg_advisory_xact_lock(MIGRATION_LOCK)))
    config = Config()
    config.set_main_option("script_location", str(MIGRATIONS))
    config.attributes["connection"] = conn
    script = ScriptDirectory.from_config(config)
    head = script.get_current_head()
    context = MigrationContext.configure(conn)
    current = context.get_current_heads()
    if not current and conn.dialect.name == "sqlite":
        _stamp_legacy(conn, context, script, shown_url, head)
    for revision in current:
        try:
            script.get_revision(revision)
        except CommandError:
            raise InputError(f"the registry {shown_url} has schema revision {revision}, newer than this gateway "
                             f"knows (its newest is {head}): run a gateway of the version that wrote it") from None
    command.upgrade(config, "head")
    if conn.dialect.name == "sqlite":
        conn.exec_driver_sql(f"PRAGMA user_version={SCHEMA_VERSION}")


def schema_revision(conn: Connection) -> str | None:
    """The revision the database is at (None: empty)."""
    heads = MigrationContext.configure(conn).get_current_heads()
    return heads[0] if heads else None


def newest_revision() -> str:
    config = Config()
    config.set_main_option("script_location", str(MIGRATIONS))
    return ScriptDirectory.from_config(config).get_current_head()


def _stamp_legacy(conn: Connection, context: MigrationContext, script: ScriptDirectory, shown_url: str,
                  head: str) -> None:
    version = conn.exec_driver_sql("PRAGMA user_version").scalar()
    if version in LEGACY_REVISIONS:
        context.stamp(script, LEGACY_REVISIONS[version])
    elif version != 0:
        raise InputError(f"{shown_url} has registry schema {version} but no Alembic revision; this gateway "
                         f"reads schemas 1 to 3 and revisions up to {head}")
    elif inspect(conn).get_table_names():
        raise InputError(f"{shown_url} has tables but no registry schema: it is not a Tendril registry")
