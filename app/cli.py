"""The ``ilpo`` console script: ``ilpo serve`` here, every other subcommand in ``ilpo.cli``.

``ilpo serve`` does not import ``ilpo.cli`` (nor torch), so the service is up in about a second.
Nothing here imports the service at module level: on a core install (no ``[service]`` extra)
the library's subcommands work and one that needs an extra says which, in one line (exit 2).
"""

from __future__ import annotations

import argparse
import importlib.util
import sys
from collections.abc import Sequence

SERVE_HELP = "start the studio service (REST API, dashboard, workers)"
EXIT_USAGE = 2

# subcommand (its leading words) -> (the extra that provides it, the modules it imports)
EXTRAS: dict[tuple[str, ...], tuple[str, tuple[str, ...]]] = {
    ("serve",): (
        "service",
        ("fastapi", "uvicorn", "sqlmodel", "sqlalchemy", "alembic", "httpx", "pydantic_settings"),
    ),
    ("expert", "train"): ("experts", ("stable_baselines3",)),
    ("dataset", "import-minari"): ("minari", ("minari",)),
    ("dataset", "export-minari"): ("minari", ("minari",)),
}


def _installed(module: str) -> bool:
    try:
        return importlib.util.find_spec(module) is not None
    except (ImportError, ValueError):  # a finder refusing it: as good as absent
        return False


def missing_extra(args: Sequence[str]) -> str | None:
    """The one-line refusal of a subcommand whose extra is not installed, or None."""
    for words, (extra, modules) in EXTRAS.items():
        if tuple(args[: len(words)]) != words:
            continue
        missing = [m for m in modules if not _installed(m)]
        if missing:
            return (
                f"ilpo {' '.join(words)}: needs the [{extra}] extra "
                f"(pip install 'ilpo-studio[{extra}]'; missing: {', '.join(missing)})"
            )
    return None


def add_serve_arguments(parser: argparse.ArgumentParser) -> argparse.ArgumentParser:
    parser.add_argument("--host", default=None, help="bind address (default: 127.0.0.1)")
    parser.add_argument("--port", type=int, default=None, help="port (default: 8000)")
    parser.add_argument(
        "--executor", choices=["local", "ray"], default=None,
        help="local worker processes (default) or Ray (RAY_ADDRESS or a local instance)",
    )  # fmt: skip
    parser.add_argument(
        "--max-workers", type=int, default=None, help="runs training at once (default: 2)"
    )
    parser.add_argument(
        "--database-url", default=None,
        help="SQLAlchemy URL (default: DATABASE_URL or an SQLite file in the data directory)",
    )  # fmt: skip
    parser.add_argument(
        "--data-dir", default=None, help="data directory (default: ILPO_DATA_DIR or ~/.local/share)"
    )
    parser.add_argument("--ray-address", default=None, help="Ray cluster address (RAY_ADDRESS)")
    parser.add_argument(
        "--public-url", default=None, help="URL workers use to reach this server (Ray clusters)"
    )
    parser.add_argument(
        "--allowed-hosts", default=None,
        help="host names clients use to reach this server, comma-separated, * for any "
        "(default: ILPO_STUDIO_ALLOWED_HOSTS or loopback, the bind address, --public-url)",
    )  # fmt: skip
    parser.add_argument(
        "--insecure-no-token", action="store_true", default=None,
        help="allow a non-loopback --host without ILPO_STUDIO_TOKEN (anyone reaching the "
        "port can then start and delete runs)",
    )  # fmt: skip
    parser.add_argument(
        "--log-level", default="info", choices=["critical", "error", "warning", "info", "debug"]
    )
    parser.add_argument(
        "--access-log", action="store_true", help="log every request (noisy: workers post often)"
    )
    return parser


def serve_parser() -> argparse.ArgumentParser:
    return add_serve_arguments(argparse.ArgumentParser(prog="ilpo serve", description=SERVE_HELP))


def serve(argv: Sequence[str]) -> int:
    args = serve_parser().parse_args(list(argv))
    from pydantic import ValidationError

    from app.settings import Settings

    try:
        settings = Settings.from_env(
            host=args.host,
            port=args.port,
            executor=args.executor,
            max_workers=args.max_workers,
            database_url=args.database_url,
            data_dir=args.data_dir,
            ray_address=args.ray_address,
            public_url=args.public_url,
            allowed_hosts=args.allowed_hosts,
            insecure_no_token=args.insecure_no_token,
        )
    except ValidationError as exc:
        first = exc.errors()[0]
        print(
            f"ilpo serve: error: {'.'.join(map(str, first['loc']))}: {first['msg']}",
            file=sys.stderr,
        )
        return 2
    try:
        settings.check_exposure()
    except ValueError as exc:
        print(f"ilpo serve: error: {exc}", file=sys.stderr)
        return 2
    if settings.insecure_no_token and not settings.token:
        print(
            f"ilpo serve: warning: listening on {settings.host} without ILPO_STUDIO_TOKEN "
            "(--insecure-no-token): anyone who can reach this port can start and delete runs",
            file=sys.stderr,
        )
    import uvicorn

    from app.main import create_app

    print(
        f"ILPO Studio on http://{settings.host}:{settings.port} (data: {settings.data_dir})",
        flush=True,
    )
    uvicorn.run(
        create_app(settings),
        host=settings.host,
        port=settings.port,
        log_level=args.log_level,
        access_log=args.access_log,
        timeout_graceful_shutdown=3,  # open SSE streams must not hold a shutdown
    )
    return 0


def full_parser() -> argparse.ArgumentParser:
    """``ilpo.cli``'s parser with ``serve`` added (for ``ilpo --help``)."""
    from ilpo.cli import build_parser

    parser = build_parser()
    for action in parser._actions:  # argparse has no public accessor for its subparsers
        if isinstance(action, argparse._SubParsersAction):
            add_serve_arguments(action.add_parser("serve", help=SERVE_HELP))
            break
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    args = list(sys.argv[1:] if argv is None else argv)
    refusal = None if "-h" in args or "--help" in args else missing_extra(args)
    if refusal is not None:
        print(refusal, file=sys.stderr)
        return EXIT_USAGE
    if args and args[0] == "serve":
        return serve(args[1:])
    try:
        from ilpo.cli import main as ilpo_main
    except ImportError as exc:  # the library CLI is missing: only serve is available
        print(f"ilpo: only 'serve' is available ({exc})", file=sys.stderr)
        return 2
    if not args or args[0] in ("-h", "--help"):
        full_parser().print_help()
        return 0 if args else 2
    return int(ilpo_main(args))


if __name__ == "__main__":
    sys.exit(main())
