"""The ``fastslam-bench`` command line.

Each verb is a module in this package with ``register(subparsers)``, which adds its sub-parser and
sets ``func`` to a callable taking the parsed arguments and returning an exit status. Verbs are found
by listing the package, so a new verb is one new module.

Exit status: 0 success, 1 a failed check (e.g. the regression gate), 2 bad input (one line on stderr,
no traceback).
"""

from __future__ import annotations

import argparse
import importlib
import pkgutil
import sys

from datasets.errors import BenchError


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line on stderr, exit 2
        self.exit(2, f"{self.prog}: error: {message}\n")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="fastslam-bench", description="Validation and benchmarking suite for FastSLAM.")
    sub = parser.add_subparsers(dest="verb", metavar="VERB", parser_class=_Parser)
    sub.required = True
    for info in sorted(pkgutil.iter_modules(__path__), key=lambda m: m.name):
        if info.name.startswith("_"):
            continue
        module = importlib.import_module(f"{__name__}.{info.name}")
        if hasattr(module, "register"):
            module.register(sub)
    return parser


def main(argv=None) -> int:
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as e:  # bad option (one line already printed, status 2) or --help (0)
        return e.code if isinstance(e.code, int) else 2
    try:
        status = args.func(args)
    except BenchError as e:
        print(f"fastslam-bench {args.verb}: error: {e}", file=sys.stderr)
        return 2
    except (OSError, KeyboardInterrupt) as e:
        msg = e.strerror if isinstance(e, OSError) and e.strerror else str(e) or type(e).__name__
        where = f"{e.filename}: " if isinstance(e, OSError) and e.filename else ""
        print(f"fastslam-bench {args.verb}: error: {where}{msg}", file=sys.stderr)
        return 2
    return int(status or 0)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
