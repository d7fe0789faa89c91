"""INSERT ... ON CONFLICT in the dialect at hand (SQLite and PostgreSQL spell it the same way)."""

from __future__ import annotations

from sqlalchemy import Connection, Table
from sqlalchemy.dialects import postgresql, sqlite


def dialect_insert(conn: Connection, table: Table):
    return (postgresql if conn.dialect.name == "postgresql" else sqlite).insert(table)


def insert_ignoring_duplicates(conn: Connection, table: Table, rows: list[dict]) -> None:
    """Insert the rows whose key is not stored yet; the others stay as they are."""
    if rows:
        conn.execute(dialect_insert(conn, table).on_conflict_do_nothing(), rows)


def upsert(conn: Connection, table: Table, row: dict, key: list[str]) -> None:
    """Insert the row, or overwrite the stored one with its key, in one statement (atomic)."""
    statement = dialect_insert(conn, table).values(**row)
    changes = {name: statement.excluded[name] for name in row if name not in key}
    conn.execute(statement.on_conflict_do_update(index_elements=key, set_=changes))
