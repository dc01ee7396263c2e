"""``python -m ilpo.native build [DIR]``: the compiled loops ahead of time (at installation, or
in the Docker image's build stage), every variant of this architecture, into DIR (default: the
package's ``prebuilt/``, which ``library()`` searches before it needs a compiler).
``python -m ilpo.native info``: which build this machine loads, as JSON."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from ilpo import native


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m ilpo.native", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)
    build = sub.add_parser("build", help="compile every variant into DIR")
    build.add_argument("directory", nargs="?", default=str(native.PREBUILT_DIR), metavar="DIR")
    build.add_argument(
        "--flag", action="append", default=[], metavar="FLAG",
        help="an extra compiler flag for every variant (e.g. -fsanitize=address)",
    )  # fmt: skip
    sub.add_parser("info", help="the build this machine loads (or why torch)")
    args = parser.parse_args(argv)
    if args.command == "build":
        try:
            built = native.build(args.directory, extra_flags=args.flag)
        except RuntimeError as err:
            print(f"ilpo.native: error: {err}", file=sys.stderr)
            return 1
        for path in built:
            print(path)
        return 0
    print(native.report().model_dump_json(exclude_none=True))
    return 0


if __name__ == "__main__":
    sys.exit(main())
