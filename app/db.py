"""Storage: the engine, migrations, transactions. SQLite-only details live here.

The server process is the only writer (workers report over HTTP), so writes are serialised by
one in-process lock, granted in arrival order (``FairLock``): a large ingest batch commits in
short transactions and re-queues between them, so no writer waits behind it for long. WAL
mode lets reads proceed while a batch commits. A PostgreSQL URL works the same way (the lock
then only costs a little parallelism).
"""

from __future__ import annotations

import collections
import threading
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from sqlalchemy import Connection, Engine, create_engine, event
from sqlmodel import Session

MIGRATIONS_DIR = Path(__file__).resolve().parent / "migrations"

#: SQLite's default SQLITE_MAX_VARIABLE_NUMBER (3.32+) is 32766; stay well under it.
MAX_VARIABLES = 30_000
#: Rows per executemany call, so one call never holds the writer lock for long.
EXECUTEMANY_CHUNK = 10_000


def make_engine(url: str, busy_timeout: float = 30.0) -> Engine:
    """``busy_timeout``: seconds a statement waits for a lock another process holds (SQLite)."""
    if url.startswith("sqlite"):
        if url.startswith("sqlite:///") and ":memory:" not in url:
            Path(url.removeprefix("sqlite:///")).parent.mkdir(parents=True, exist_ok=True)
        engine = create_engine(
            url,
            connect_args={"check_same_thread": False, "timeout": busy_timeout},
            pool_size=8,
            max_overflow=40,  # one per threadpool thread: a read never waits for a connection
        )

        @event.listens_for(engine, "connect")
        def _sqlite_pragmas(dbapi_conn: Any, _record: Any) -> None:
            cur = dbapi_conn.cursor()
            cur.execute("PRAGMA journal_mode=WAL")
            cur.execute("PRAGMA synchronous=NORMAL")  # durable at checkpoints; safe with WAL
            cur.execute(f"PRAGMA busy_timeout={int(busy_timeout * 1000)}")
            cur.execute("PRAGMA foreign_keys=ON")
            cur.execute("PRAGMA cache_size=-65536")  # 64 MiB page cache for series reads
            cur.close()

        return engine
    return create_engine(url, pool_pre_ping=True)


def _alembic_config(connection: Connection) -> Any:
    from alembic.config import Config

    cfg = Config()
    cfg.set_main_option("script_location", str(MIGRATIONS_DIR))
    cfg.attributes["connection"] = connection
    return cfg


def upgrade(engine: Engine, revision: str = "head") -> None:
    """Applies the Alembic migrations (versioned in app/migrations/versions)."""
    from alembic import command

    with engine.begin() as conn:
        command.upgrade(_alembic_config(conn), revision)


def current_revision(engine: Engine) -> str | None:
    from alembic.runtime.migration import MigrationContext

    with engine.connect() as conn:
        return MigrationContext.configure(conn).get_current_revision()


class FairLock:
    """A reentrant lock granted first come, first served.

    ``threading.Lock`` lets a thread that releases and re-acquires at once win again: a
    batch split into many transactions would still starve everyone else (heartbeats,
    status writes). Here a released lock goes to the longest waiter."""

    def __init__(self) -> None:
        self._cond = threading.Condition(threading.Lock())
        self._owner: int | None = None
        self._depth = 0
        self._queue: collections.deque[int] = collections.deque()

    def acquire(self, blocking: bool = True, timeout: float = -1) -> bool:
        me = threading.get_ident()
        with self._cond:
            if self._owner == me:
                self._depth += 1
                return True
            if self._owner is None and not self._queue:
                self._owner, self._depth = me, 1
                return True
            if not blocking:
                return False
            self._queue.append(me)
            granted = self._cond.wait_for(
                lambda: self._owner is None and self._queue[0] == me,
                None if timeout < 0 else timeout,
            )
            self._queue.remove(me)
            if not granted:
                self._cond.notify_all()
                return False
            self._owner, self._depth = me, 1
            return True

    def release(self) -> None:
        with self._cond:
            if self._owner != threading.get_ident():
                raise RuntimeError("release of a FairLock this thread does not hold")
            self._depth -= 1
            if self._depth == 0:
                self._owner = None
                self._cond.notify_all()

    def __enter__(self) -> FairLock:
        self.acquire()
        return self

    def __exit__(self, *exc: object) -> None:
        self.release()


class Database:
    """Engine + the writer lock. ``read()`` and ``write()`` yield sessions."""

    def __init__(self, url: str, busy_timeout: float = 30.0) -> None:
        self.url = url
        self.engine = make_engine(url, busy_timeout)
        self.lock = FairLock()

    @property
    def dialect(self) -> str:
        return self.engine.dialect.name

    def migrate(self) -> None:
        with self.lock:
            upgrade(self.engine)

    @contextmanager
    def read(self) -> Iterator[Session]:
        with Session(self.engine, expire_on_commit=False) as session:
            yield session

    @contextmanager
    def write(self) -> Iterator[Session]:
        """One transaction under the writer lock; commits on success, rolls back on error."""
        with self.lock, Session(self.engine, expire_on_commit=False) as session:
            try:
                yield session
                session.commit()
            except BaseException:
                session.rollback()
                raise

    def close(self) -> None:
        self.engine.dispose()


def executemany(session: Session, sql: str, rows: Sequence[Sequence[Any]]) -> None:
    """Runs a positional-parameter statement (``?`` placeholders) for many rows at once.

    Goes straight to the DBAPI cursor's executemany: one prepared statement, no per-row
    SQLAlchemy overhead, no bound-variable limit. Other drivers get their paramstyle.
    """
    if not rows:
        return
    conn = session.connection()
    style = conn.dialect.paramstyle
    if style in ("format", "pyformat"):
        sql = sql.replace("?", "%s")
    for start in range(0, len(rows), EXECUTEMANY_CHUNK):
        conn.exec_driver_sql(sql, list(rows[start : start + EXECUTEMANY_CHUNK]))


def in_chunks(values: Sequence[Any], per_row: int = 1) -> Iterator[Sequence[Any]]:
    """Splits ``values`` so a statement binding ``per_row`` variables each stays under the
    SQLite variable limit."""
    size = max(1, MAX_VARIABLES // max(1, per_row))
    for start in range(0, len(values), size):
        yield values[start : start + size]
