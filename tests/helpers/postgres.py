"""A real PostgreSQL server for the tests, from Debian's ``postgresql`` package, in a temporary folder.

initdb, then ``pg_ctl start`` on a free port of 127.0.0.1 (its unix socket inside the folder too),
one server a test session; each test gets a database of its own, copied from a migrated template.
The server refuses to run as root, so as root it runs as the ``postgres`` user (or ``nobody``).
Where the package is missing the tests skip with the reason; TENDRIL_REQUIRE_POSTGRES=1 (CI) fails them.
"""

from __future__ import annotations

import glob
import os
import pwd
import shutil
import subprocess
import tempfile
import uuid
from pathlib import Path

import psycopg
import pytest

from tendril.processes import free_port

USER, PASSWORD = "tendril", "pg-test-secret"  # a password, so the tests can check that none is printed
TEMPLATE = "registry_template"
# A throwaway server: durability is SQLite's test (tests/api/test_durability.py); here only speed counts.
FAST = ("-c", "fsync=off", "-c", "synchronous_commit=off", "-c", "full_page_writes=off")


def postgres_bin() -> Path | None:
    """The folder of initdb and pg_ctl: Debian's versioned folder (the newest), else wherever PATH has them."""
    found = sorted(glob.glob("/usr/lib/postgresql/*/bin/pg_ctl"), key=lambda p: int(Path(p).parts[-3]))
    if found:
        return Path(found[-1]).parent
    on_path = shutil.which("pg_ctl")
    return Path(on_path).resolve().parent if on_path else None


def unavailable(reason: str) -> None:
    """Skip here; fail where the server is required (CI installs it: scripts/setup.sh --tests)."""
    (pytest.fail if os.environ.get("TENDRIL_REQUIRE_POSTGRES") == "1" else pytest.skip)(reason)


class PostgresServer:
    def __init__(self, bin_dir: Path):
        self.bin_dir, self.port = bin_dir, free_port()
        self.folder = Path(tempfile.mkdtemp(prefix="tendril-pg-"))
        self.data, self.sockets = self.folder / "data", self.folder / "sockets"
        self.sockets.mkdir()
        self.account = self._account()
        if self.account is not None:
            uid, gid = self.account.pw_uid, self.account.pw_gid
            for path in (self.folder, self.sockets):
                os.chown(path, uid, gid)

    def start(self) -> None:
        password_file = self.folder / "password"
        password_file.write_text(PASSWORD + "\n")
        if self.account is not None:
            os.chown(password_file, self.account.pw_uid, self.account.pw_gid)
        self._run("initdb", "-D", str(self.data), "-U", USER, "--pwfile", str(password_file), "-A", "scram-sha-256",
                  "-E", "UTF8", "--locale", "C.UTF-8", "--no-sync")
        options = " ".join(("-p", str(self.port), "-k", str(self.sockets), "-c", "listen_addresses=127.0.0.1",
                            "-c", "max_connections=200", *FAST))
        self._run("pg_ctl", "start", "-w", "-t", "60", "-D", str(self.data), "-l", str(self.folder / "server.log"),
                  "-o", options)
        with self.admin() as conn:
            conn.execute(f"CREATE DATABASE {TEMPLATE}")

    def stop(self) -> None:
        try:
            if (self.data / "postmaster.pid").exists():
                self._run("pg_ctl", "stop", "-D", str(self.data), "-m", "immediate", "-w")
        finally:
            shutil.rmtree(self.folder, ignore_errors=True)

    def url(self, database: str) -> str:
        return f"postgresql://{USER}:{PASSWORD}@127.0.0.1:{self.port}/{database}"

    def admin(self) -> psycopg.Connection:
        return psycopg.connect(host="127.0.0.1", port=self.port, user=USER, password=PASSWORD, dbname="postgres",
                               autocommit=True)

    def create_database(self, template: str | None = TEMPLATE) -> str:
        """A new empty database (or a copy of ``template``, migrated once a session); its name."""
        name = f"t_{uuid.uuid4().hex[:16]}"
        with self.admin() as conn:
            conn.execute(f"CREATE DATABASE {name}" + (f" TEMPLATE {template}" if template else ""))
        return name

    def drop_database(self, name: str) -> None:
        with self.admin() as conn:
            conn.execute(f"DROP DATABASE IF EXISTS {name} WITH (FORCE)")

    def _run(self, tool: str, *args: str) -> None:
        command = [str(self.bin_dir / tool), *args]
        if self.account is not None:
            command = ["runuser", "-u", self.account.pw_name, "--", *command]
        done = subprocess.run(command, capture_output=True, text=True, timeout=120, cwd=self.folder)
        if done.returncode != 0:
            log = self.folder / "server.log"
            tail = log.read_text()[-2000:] if log.exists() else ""
            raise RuntimeError(f"{tool} failed ({done.returncode}): {done.stderr.strip()[-2000:]}\n{tail}")

    @staticmethod
    def _account() -> pwd.struct_passwd | None:
        """Who runs the server: ourselves, or, as root (which PostgreSQL refuses), postgres or nobody."""
        if os.geteuid() != 0:
            return None
        for name in ("postgres", "nobody"):
            try:
                return pwd.getpwnam(name)
            except KeyError:
                continue
        raise RuntimeError("running as root, and there is neither a postgres nor a nobody user to run PostgreSQL as")


def start_server() -> PostgresServer:
    bin_dir = postgres_bin()
    if bin_dir is None or not (bin_dir / "initdb").exists():
        unavailable("needs PostgreSQL's server (Debian package postgresql: initdb and pg_ctl)")
    server = PostgresServer(bin_dir)
    try:
        server.start()
    except BaseException:
        server.stop()
        raise
    return server
