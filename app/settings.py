"""Service settings: one frozen pydantic-settings model, read from the environment,
overridable by the CLI.

Every field has an environment variable (``ILPO_STUDIO_<FIELD>``, except ``DATABASE_URL``,
``ILPO_DATA_DIR`` and ``RAY_ADDRESS``, which keep their conventional names); an empty one
counts as unset. ``Settings.from_env(**overrides)`` is what ``ilpo serve`` and the tests use.
The token is a ``SecretStr``: its repr, the logs and every reply show ``**********``; only
the guard reads it (``token_value``).
"""

from __future__ import annotations

import ipaddress
import sys
from collections.abc import Mapping
from contextvars import ContextVar
from pathlib import Path
from typing import Annotated, Any, Literal
from urllib.parse import urlsplit

from pydantic import Field, SecretStr, field_validator
from pydantic_settings import (
    BaseSettings,
    EnvSettingsSource,
    NoDecode,
    PydanticBaseSettingsSource,
    SettingsConfigDict,
)

from ilpo.paths import data_dir

ExecutorName = Literal["local", "ray"]
LOOPBACK_NAMES = ("localhost", "127.0.0.1", "::1")
WILDCARD_HOSTS = ("0.0.0.0", "::", "")
MIN_TOKEN_LENGTH = 12


def is_loopback(host: str) -> bool:
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host.strip("[]")).is_loopback
    except ValueError:
        return False


_PACKAGE_DIR = Path(__file__).resolve().parent


def _default_static_dir() -> Path:
    checkout = _PACKAGE_DIR.parent / "static"
    if (checkout / "index.html").is_file():
        return checkout
    return Path(sys.prefix) / "share" / "ilpo-studio" / "static"  # pyproject data-files


def _default_reproduction_file() -> Path:
    from ilpo.paths import REPRODUCTION_JSON  # not ilpo.paper: a second of imports at start

    return REPRODUCTION_JSON


# ``from_env(env=...)``'s mapping, read instead of os.environ while it builds the settings
_ENVIRON: ContextVar[Mapping[str, str] | None] = ContextVar("settings_environ", default=None)


class _Environ(EnvSettingsSource):
    """The environment variables: os.environ, or the mapping ``from_env`` was given."""

    def _load_env_vars(self) -> Mapping[str, str | None]:
        given = _ENVIRON.get()
        if given is None:
            return super()._load_env_vars()
        return {
            (k if self.case_sensitive else k.lower()): v
            for k, v in given.items()
            if v or not self.env_ignore_empty
        }


class Settings(BaseSettings):
    model_config = SettingsConfigDict(
        env_prefix="ILPO_STUDIO_",
        env_ignore_empty=True,  # VAR= is unset, as before pydantic-settings
        frozen=True,
        extra="forbid",
        populate_by_name=True,  # overrides by field name beside the env aliases
    )

    host: str = "127.0.0.1"
    port: int = Field(8000, ge=0, le=65535)
    data_dir: Path = Field(default_factory=data_dir, validation_alias="ILPO_DATA_DIR")
    database_url: str | None = Field(None, validation_alias="DATABASE_URL")
    """SQLAlchemy URL; None means ``sqlite:///<data_dir>/studio.db``."""
    db_busy_timeout: float = Field(30.0, gt=0, le=3600)
    """Seconds a write waits for a lock another process holds on the SQLite file; then the
    request is answered 503 with ``Retry-After`` (workers retry it)."""
    token: SecretStr | None = None
    """ILPO_STUDIO_TOKEN: when set, every mutating request must carry it."""
    allowed_hosts: Annotated[tuple[str, ...], NoDecode] = ()
    """Host names requests may address (the ``Host`` header) and mutating requests may come
    from (``Origin``); comma-separated in ILPO_STUDIO_ALLOWED_HOSTS, ``*`` for any. Empty:
    the loopback names, the bind address and ``public_url``'s host."""
    insecure_no_token: bool = False
    """Allow a non-loopback bind without a token (anyone who reaches the port has control)."""
    executor: ExecutorName = "local"
    max_workers: int = Field(2, ge=1, le=1024)
    """Training runs at once."""
    worker_nice: int = Field(10, ge=0, le=19)
    """How much lower than the server's the training workers' CPU priority is (``os.nice`` in
    the worker, and its session's autogroup on Linux): the dashboard, and a browser on the
    same machine, stay quick while trainings use every core. 0: the same."""
    fork_server: bool = True
    """Local workers are forked by a fork server that imported the pipeline (torch) once: a
    job starts in a fraction of a second (``app.executors.forkserver``). Off
    (``ILPO_STUDIO_FORK_SERVER=0``): ``python -m app.worker`` per job, as it falls back to
    when the fork server cannot start, refuses or dies."""
    max_analysis_workers: int = Field(1, ge=1, le=64)
    """Dataset analyses at once, in their own lane beside the runs' ``max_workers``."""
    public_url: str | None = None
    """URL workers use to reach the ingest endpoint; None means http://<host>:<port>."""
    ray_address: str | None = Field(None, validation_alias="RAY_ADDRESS")
    ray_num_cpus: int | None = None
    """CPUs of a local Ray instance started by the server (ignored with an address)."""
    static_dir: Path = Field(default_factory=lambda: _default_static_dir())
    """The dashboard: the checkout's static/, or the copy a wheel installs under share/."""
    pipeline: str = "ilpo.running.pipeline:run_pipeline"
    """Callable the workers run for a run; an operator setting, never taken from a request."""
    analysis: str = "ilpo.diagnostics.selection:run_analysis"
    """Callable the workers run for a dataset analysis."""
    group: str = "ilpo.running.group:run_group"
    """Callable the workers run for a sweep's group of seeds (``run_group``'s signature)."""
    max_queued: int = Field(10_000, ge=1)
    """Most runs and analyses waiting in the queue; a sweep that does not fit is refused."""
    upload_limit: int = Field(256 * 1024 * 1024, ge=1024)
    """Largest dataset upload in bytes (larger: 413)."""
    ingest_limit: int = Field(32 * 1024 * 1024, ge=1024)
    """Largest ingest request body in bytes."""
    body_limit: int = Field(1024 * 1024, ge=1024)
    """Largest request body of every other route (run, sweep, analysis, external-run
    requests) in bytes; counted as it streams in (larger: 413, see ``app.limits``)."""
    heartbeat_interval: float = Field(1.0, gt=0)
    """Seconds between a worker's heartbeats (empty ingest batches)."""
    heartbeat_timeout: float = Field(30.0, gt=0)
    """A running worker silent this long is killed and marked crashed."""
    start_timeout: float = Field(600.0, gt=0)
    """A started worker that has not reported at all after this long is killed (crashed)."""
    cancel_grace: float = Field(10.0, ge=0)
    """Seconds between the graceful stop (SIGTERM) and SIGKILL."""
    supervisor_interval: float = Field(0.25, gt=0)
    flush_interval: float = Field(0.2, gt=0)
    """How often a worker sends its buffered metric points."""
    max_series_per_job: int = Field(10_000, ge=1)
    read_cache_mb: int = Field(64, ge=0)
    """Memory for encoded metric-read replies (0: no cache; every read hits the database)."""
    report_timeout: float = Field(120.0, ge=0)
    """How long a worker that cannot reach the server retries its final report before it
    exits; the server backfills its points from the journal (out/metrics.jsonl) later."""
    collapse_webhook: str | None = None
    """URL that receives a JSON POST when a run collapses (once per run; retried with
    backoff). Empty: no webhook."""
    webhook_retries: int = Field(5, ge=0, le=100)
    """Retries of a failed webhook delivery (a 5xx reply or no connection)."""
    webhook_backoff: float = Field(1.0, gt=0)
    """Seconds before the first retry; each further retry waits twice as long."""
    reproduction_file: Path = Field(default_factory=lambda: _default_reproduction_file())
    """The Paper page's data: what ``experiments/reproduce.py`` writes (shipped in the
    package, ``ilpo/assets/reproduction.json``)."""

    @classmethod
    def settings_customise_sources(
        cls,
        settings_cls: type[BaseSettings],
        init_settings: PydanticBaseSettingsSource,
        env_settings: PydanticBaseSettingsSource,
        dotenv_settings: PydanticBaseSettingsSource,
        file_secret_settings: PydanticBaseSettingsSource,
    ) -> tuple[PydanticBaseSettingsSource, ...]:
        # overrides, then the environment (no .env file, no secrets directory: as before)
        return init_settings, _Environ(settings_cls)

    @field_validator("host")
    @classmethod
    def _bare_host(cls, value: str) -> str:
        # "[::1]" is a URL's spelling; the socket binds "::1" (worker_url adds the brackets)
        value = value.strip()
        if value.startswith("[") and value.endswith("]"):
            return value[1:-1]
        return value

    @field_validator("token")
    @classmethod
    def _long_token(cls, value: SecretStr | None) -> SecretStr | None:
        if value is not None and len(value.get_secret_value()) < MIN_TOKEN_LENGTH:
            raise ValueError(
                f"ILPO_STUDIO_TOKEN must be at least {MIN_TOKEN_LENGTH} characters (a guessable "
                "token guards nothing); e.g. python -c 'import secrets; "
                "print(secrets.token_urlsafe(24))'"
            )
        return value

    @field_validator("allowed_hosts", mode="before")
    @classmethod
    def _split_hosts(cls, value: Any) -> Any:
        if isinstance(value, str):
            return tuple(h.strip() for h in value.split(",") if h.strip())
        return value

    @field_validator("token", mode="before")
    @classmethod
    def _no_empty_token(cls, value: Any) -> Any:
        raw = value.get_secret_value() if isinstance(value, SecretStr) else value
        return None if raw == "" else value

    @property
    def token_value(self) -> str | None:
        """The token itself, for the guard's comparison: never log or return it."""
        return None if self.token is None else self.token.get_secret_value()

    @property
    def trusted_hosts(self) -> frozenset[str]:
        """What the guard admits in ``Host`` and ``Origin`` (lower case, no port)."""
        if self.allowed_hosts:
            return frozenset(h.lower().strip("[]").rstrip(".") for h in self.allowed_hosts)
        hosts = set(LOOPBACK_NAMES)
        if self.host not in WILDCARD_HOSTS:
            hosts.add(self.host.lower().strip("[]"))
        if self.public_url:
            public = urlsplit(self.public_url).hostname
            if public:
                hosts.add(public.lower())
        return frozenset(hosts)

    def check_exposure(self) -> None:
        """Refuses (ValueError) a bind beyond loopback without a token, unless asked for."""
        if is_loopback(self.host) or self.token or self.insecure_no_token:
            return
        raise ValueError(
            f"listening on {self.host} without ILPO_STUDIO_TOKEN would let anyone who can "
            "reach this port start and delete runs: set ILPO_STUDIO_TOKEN, bind 127.0.0.1, or "
            "pass --insecure-no-token (ILPO_STUDIO_INSECURE_NO_TOKEN=1) if you mean it"
        )

    @property
    def resolved_database_url(self) -> str:
        if self.database_url:
            return self.database_url
        return f"sqlite:///{self.data_dir / 'studio.db'}"

    @property
    def worker_url(self) -> str:
        if self.public_url:
            return self.public_url.rstrip("/")
        host = self.host
        if host in WILDCARD_HOSTS:
            host = "127.0.0.1"  # a wildcard bind is reached on loopback by local workers
        if ":" in host and not host.startswith("["):
            host = f"[{host}]"
        return f"http://{host}:{self.port}"

    @classmethod
    def from_env(cls, env: Mapping[str, str] | None = None, **overrides: Any) -> Settings:
        """Settings from environment variables (``env``, default os.environ), then
        ``overrides`` by field name (None values are ignored)."""
        given = _ENVIRON.set(None if env is None else dict(env))
        try:
            return cls(**{k: v for k, v in overrides.items() if v is not None})
        finally:
            _ENVIRON.reset(given)
