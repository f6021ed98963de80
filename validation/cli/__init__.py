# PYTHON_ARGCOMPLETE_OK
"""The ``fastslam-bench`` command line.

Each verb is a module in this package with ``register(subparsers)``, which adds its sub-parser and
sets ``func`` to a callable taking the parsed arguments and returning an exit status. Verbs are found
by listing the package, so a new verb is one new module.

Registration is cheap: building the parser imports every verb module, so a verb module imports only
the standard library (and light modules of ours: ``validation.registry``, ``validation.profiles``) at
its top, and numpy, pandas, scipy, gtsam, matplotlib, duckdb inside its ``run``. ``fastslam-bench
--help`` then loads none of them (a test checks; ``benchmarks/bench_cli_startup.py`` measures the
start-up time, docs/measurements.md has the numbers). Every verb's ``--help`` ends with examples (``EXAMPLES``).

Shell completion (argcomplete): ``eval "$(register-python-argcomplete fastslam-bench)"`` in bash/zsh,
or ``activate-global-python-argcomplete`` once.

Exit status: 0 success, 1 a failed check (e.g. the regression gate), 2 bad input (one line on stderr,
no traceback).
"""

from __future__ import annotations

import argparse
import importlib
import os
import pkgutil
import sys

EXAMPLES = """examples:
  fastslam-bench demo                                  # a small sweep and its report (< 3 min)
  fastslam-bench simulate -o log.npz --seed 1
  fastslam-bench run fastslam2 log.npz -o est.npz
  fastslam-bench metrics log.npz est.npz --stats
  fastslam-bench sweep --profile ci -o out/ci && fastslam-bench gate out/ci --reference validation/reference/ci.json
  fastslam-bench VERB --help                           # each verb's options and examples

environment:
  FASTSLAM_BENCH_DATA_DIR, FASTSLAM_BENCH_DATA_PATH, FASTSLAM_BENCH_DATA_URL   where data is cached, found,
      fetched from (data --help); DASK_SCHEDULER_ADDRESS   sweep on a dask cluster (sweep --help);
      GITHUB_STEP_SUMMARY   gate appends its table there
"""


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line on stderr, exit 2
        self.exit(2, f"{self.prog}: error: {message}\n")


class _Version(argparse.Action):
    """``--version``: the package version (and the source tree's git describe), looked up only when asked."""

    def __init__(self, option_strings, dest=argparse.SUPPRESS, default=argparse.SUPPRESS, help=None):
        super().__init__(option_strings, dest=dest, default=default, nargs=0, help=help)

    def __call__(self, parser, namespace, values, option_string=None):
        from datasets.version import package_version
        from validation.rundir.store import code_version

        code = code_version()
        print(f"fastslam-bench {package_version()}" + (f" (code {code})" if code != "unknown" else ""))
        parser.exit(0)


class LazyText:
    """A help text computed when the help is shown (argparse only formats it then): lets a verb show a
    default read from a heavy module without importing it while the parser is built."""

    def __init__(self, fn):
        self._fn = fn

    def __str__(self) -> str:
        return str(self._fn())

    def __mod__(self, params) -> str:
        return str(self) % params

    def strip(self) -> str:
        return str(self).strip()

    def __bool__(self) -> bool:
        return True

    def __contains__(self, x) -> bool:  # argcomplete asks ``"%" in action.help``
        return x in str(self)

    def __getattr__(self, name):  # any other str method (argcomplete, formatters) on the computed text
        if name.startswith("__"):
            raise AttributeError(name)
        return getattr(str(self), name)


class LazyChoices:
    """``choices`` computed when first needed (parsing the option, or showing the help)."""

    def __init__(self, fn):
        self._fn = fn
        self._items = None

    def _get(self) -> list:
        if self._items is None:
            self._items = list(self._fn())
        return self._items

    def __contains__(self, x) -> bool:
        return x in self._get()

    def __iter__(self):
        return iter(self._get())

    def __len__(self) -> int:
        return len(self._get())


def add_verb(sub, name: str, help: str, examples: str, description: str | None = None, **kw):
    """A verb's sub-parser with its one-line help, a description and an ``examples:`` epilog. The
    description is one paragraph: its line breaks are folded (so it may be written as a triple-quoted
    block), and without one it is the help as a sentence."""
    description = " ".join(description.split()) if description else help[:1].upper() + help[1:] + "."
    return sub.add_parser(name, help=help, description=description,
                          epilog=examples, formatter_class=argparse.RawDescriptionHelpFormatter, **kw)


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="fastslam-bench", description="Validation and benchmarking suite for FastSLAM.",
                     epilog=EXAMPLES, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--version", action=_Version, help="print the version and exit")
    sub = parser.add_subparsers(dest="verb", metavar="VERB", parser_class=_Parser)
    sub.required = True
    for info in sorted(pkgutil.iter_modules(__path__), key=lambda m: m.name):
        if info.name.startswith("_"):
            continue
        module = importlib.import_module(f"{__name__}.{info.name}")
        if hasattr(module, "register"):
            module.register(sub)
    return parser


def _autocomplete(parser) -> None:
    """Shell completion: only when the shell asks (argcomplete sets _ARGCOMPLETE); exits there."""
    if "_ARGCOMPLETE" not in os.environ:
        return
    try:
        import argcomplete
    except ImportError:  # pragma: no cover - argcomplete is a dependency
        return
    from ._complete import attach

    attach(parser)  # regimes, profiles, estimators, courses, dataset names
    argcomplete.autocomplete(parser)


def _broken_pipe() -> int:
    """Point stdout at /dev/null (so the interpreter's final flush raises nothing) and give SIGPIPE's status."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
    except (OSError, ValueError):  # stdout is not a file descriptor (captured): nothing to redirect
        pass
    return 128 + 13  # 141: killed by SIGPIPE, what `yes | head` reports


def main(argv=None) -> int:
    parser = build_parser()
    _autocomplete(parser)
    try:
        args = parser.parse_args(argv)
    except SystemExit as e:  # bad option (one line already printed, status 2) or --help (0)
        return e.code if isinstance(e.code, int) else 2
    from datasets.errors import BenchError  # here: --help never imports datasets (numpy)

    try:
        status = args.func(args)
    except BenchError as e:
        print(f"fastslam-bench {args.verb}: error: {e}", file=sys.stderr)
        return 2
    except BrokenPipeError:  # the reader went away (`... --json | head`): stop quietly, as a Unix filter does
        return _broken_pipe()
    except (OSError, KeyboardInterrupt) as e:
        from datasets.files import environment_fault, is_environment_fault

        if is_environment_fault(e):  # a full disk: one line saying the command can be run again
            print(f"fastslam-bench {args.verb}: error: {environment_fault(e, args.verb)}", file=sys.stderr)
            return 2
        msg = e.strerror if isinstance(e, OSError) and e.strerror else str(e) or type(e).__name__
        where = f"{e.filename}: " if isinstance(e, OSError) and e.filename else ""
        print(f"fastslam-bench {args.verb}: error: {where}{msg}", file=sys.stderr)
        return 2
    return int(status or 0)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
