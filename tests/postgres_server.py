"""A throw-away PostgreSQL server for tests and benchmarks: Debian's binaries, a data
directory in a temp dir, a unix socket in that dir only (no TCP port, nothing shared).

``scripts/install-postgres.sh`` installs the binaries when missing (``scripts/test.sh`` runs it).
initdb refuses to run as root, so as root the server runs as the ``postgres`` user (created by
Debian's package) or ``nobody``, via ``runuser``.

    server = PostgresServer.start()       # raises PostgresUnavailable with the reason
    url = server.create_database("t1")    # postgresql+psycopg://studio@/t1?host=...
    server.stop()
"""

from __future__ import annotations

import contextlib
import glob
import os
import pwd
import shutil
import subprocess
import tempfile
import time
from pathlib import Path

USER = "studio"
PORT = 5432  # only names the socket file: the socket lives in our own directory


class PostgresUnavailable(RuntimeError):
    """Why no server could be started (the tests skip with this message)."""


def bin_dir() -> Path | None:
    """Directory holding initdb and pg_ctl: PG_BIN, PATH, or Debian's /usr/lib/postgresql/N."""
    if os.environ.get("PG_BIN"):
        return Path(os.environ["PG_BIN"])
    found = shutil.which("initdb")
    if found and shutil.which("pg_ctl"):
        return Path(found).parent
    versions = sorted(
        glob.glob("/usr/lib/postgresql/*/bin/initdb"),
        key=lambda p: int(Path(p).parts[-3]) if Path(p).parts[-3].isdigit() else 0,
    )
    return Path(versions[-1]).parent if versions else None


def _run_as() -> str | None:
    """The unprivileged user to run as when we are root (None: run as ourselves)."""
    if os.geteuid() != 0:
        return None
    for name in ("postgres", "nobody"):
        with contextlib.suppress(KeyError):
            pwd.getpwnam(name)
            return name
    raise PostgresUnavailable("running as root and neither a 'postgres' nor a 'nobody' user")


class PostgresServer:
    def __init__(self, root: Path, bindir: Path, user: str | None) -> None:
        self.root = root
        self.bindir = bindir
        self.user = user
        self.data = root / "data"
        self.socket_dir = root / "sock"
        self.log = root / "postgres.log"

    def _cmd(self, *args: str) -> list[str]:
        return ["runuser", "-u", self.user, "--", *args] if self.user else list(args)

    def _check(self, *args: str, timeout: float = 120) -> None:
        proc = subprocess.run(
            self._cmd(*args), capture_output=True, text=True, timeout=timeout, cwd=self.root
        )
        if proc.returncode != 0:
            tail = (proc.stdout + proc.stderr)[-1500:]
            with contextlib.suppress(OSError):
                tail += "\n" + self.log.read_text()[-1500:]
            raise PostgresUnavailable(f"{Path(args[0]).name} failed ({proc.returncode}): {tail}")

    @classmethod
    def start(cls, options: str = "-c fsync=off -c full_page_writes=off") -> PostgresServer:
        """initdb + pg_ctl start; ``options`` go to the postgres command line."""
        try:
            import psycopg  # noqa: F401
        except ImportError as exc:
            raise PostgresUnavailable("psycopg is not installed (pip install -e '.[dev]')") from exc
        bindir = bin_dir()
        if bindir is None or not (bindir / "pg_ctl").exists():
            raise PostgresUnavailable(
                "PostgreSQL server binaries (initdb, pg_ctl) not found: run "
                "scripts/install-postgres.sh (apt-get install postgresql) or set PG_BIN"
            )
        user = _run_as()
        # A short path: a unix socket path must stay under ~107 bytes.
        root = Path(tempfile.mkdtemp(prefix="pg", dir="/tmp"))
        server = cls(root, bindir, user)
        server.socket_dir.mkdir()
        if user:
            uid, gid = pwd.getpwnam(user).pw_uid, pwd.getpwnam(user).pw_gid
            for path in (root, server.socket_dir):
                os.chown(path, uid, gid)
        try:
            server._check(
                str(bindir / "initdb"), "-D", str(server.data), "-U", USER, "-A", "trust",
                "-E", "UTF8", "--locale=C", "--no-sync", "--no-instructions",
            )  # fmt: skip
            server._check(
                str(bindir / "pg_ctl"), "-D", str(server.data), "-l", str(server.log), "-w",
                "-t", "90", "-o",
                f"-k {server.socket_dir} -c listen_addresses= -p {PORT} "
                f"-c max_connections=200 {options}",
                "start",
            )  # fmt: skip
        except BaseException:
            server._cleanup()
            raise
        return server

    def dsn(self, dbname: str = "postgres") -> str:
        return f"host={self.socket_dir} port={PORT} user={USER} dbname={dbname}"

    def url(self, dbname: str) -> str:
        return f"postgresql+psycopg://{USER}@/{dbname}?host={self.socket_dir}&port={PORT}"

    def create_database(self, name: str) -> str:
        """A new empty database; returns its SQLAlchemy URL."""
        import psycopg

        with psycopg.connect(self.dsn(), autocommit=True) as conn:
            conn.execute(f'CREATE DATABASE "{name}"')
        return self.url(name)

    def stop(self) -> None:
        with contextlib.suppress(Exception):
            self._check(
                str(self.bindir / "pg_ctl"), "-D", str(self.data), "-m", "immediate", "-w", "stop",
                timeout=60,
            )  # fmt: skip
        self._cleanup()

    def _cleanup(self) -> None:
        pid_file = self.data / "postmaster.pid"
        with contextlib.suppress(OSError, ValueError, ProcessLookupError):
            os.kill(int(pid_file.read_text().split()[0]), 9)  # the stop did not happen
            time.sleep(0.2)
        shutil.rmtree(self.root, ignore_errors=True)
