"""What the benchmarks share: the start of their argument parsers and the load line.

The machine is shared, so a benchmark reports the best of ``--repeat`` runs of each configuration
and prints the load average beside its numbers (``load_line``)."""

from __future__ import annotations

import argparse
import os


def timing_parser(doc: str, repeat: int) -> argparse.ArgumentParser:
    """A parser described by the first line of ``doc`` (the script's docstring), with ``--repeat``."""
    ap = argparse.ArgumentParser(description=doc.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=repeat,
                    help="runs of each configuration; the best is reported (default %(default)s)")
    return ap


def load_line() -> str:
    """The load average now, as the benchmarks print it."""
    return "load average (1, 5, 15 min): " + ", ".join(f"{x:.2f}" for x in os.getloadavg())


def victoria_parser(doc: str, seeds: int = 8) -> argparse.ArgumentParser:
    """The Victoria Park seed benchmarks' parser: ``--reference DIR`` (``victoria_eval.py --only smoother ekf
    --save DIR``), ``--seeds``, ``--start`` and ``--duration`` (the window, in steps) and ``--noise`` (the loader's)."""
    ap = argparse.ArgumentParser(description=doc.splitlines()[0])
    ap.add_argument("--reference", required=True, metavar="DIR")
    ap.add_argument("--seeds", type=int, default=seeds)
    ap.add_argument("--start", type=int, default=None)
    ap.add_argument("--duration", type=int, default=None)
    ap.add_argument("--noise", default=None, help="the loader's noise (default: its default, conditional)")
    return ap
