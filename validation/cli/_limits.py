"""Up-front limits of the command line: every size a user controls is checked before work
starts; a refusal is one line on stderr and exit 2 naming the option and the limit.

==========================  ==============================  =============================================
option                      limit                           override
==========================  ==============================  =============================================
``--seed``                  0 .. 2^63 - 1                   none
``--particles``             1 .. 100 000 (also ``--set      ``--allow-large``
                            n_particles=``)
``--loops`` (simulate)      >= 1 and at most                ``--allow-large``
                            ``datasets.limits.MAX_STEPS``
                            (2 000 000) control steps
                            estimated (loops x loop length
                            / (speed x dt))
``--inflation``             1e-6 .. 1e3                     none (``datasets.limits.SCALE_RANGE``)
``--sigma-*`` (mrclam)      positive, at most 1e4           none (``datasets.limits.MAX_SIGMA``)
``--dt`` (mrclam)           1e-6 .. 1e3 s, and the window   ``--allow-large`` lifts the step limit
                            at most ``MAX_STEPS`` steps
``--start``, ``--duration`` finite, non-negative /          none
                            positive
``--workers``               1 .. 1024                       none
``--resample-threshold``    0 .. 1                          none
``--divergence-threshold``  positive, finite                none
sweep file ``seeds``        at most 10 000; seeds x         ``sweep --allow-large``
                            regimes x configurations at
                            most 200 000 tasks
sweep file ``loops``        at most ``MAX_STEPS`` estimated ``sweep --allow-large``
                            control steps per trial
sweep ``n_particles``       at most 100 000                 ``sweep --allow-large``
sweep ``inflation``,        1e-6 .. 1e3                     none
``motion_scale``,
``sensor_scale``
==========================  ==============================  =============================================

Output files: see :func:`datasets.files.check_output` (an input is never overwritten, nothing but a
regular file is replaced, an existing file only if this suite wrote it or with ``--force``).
"""

from __future__ import annotations

import argparse
import math

# datasets.limits' values, restated because importing the datasets package pulls in numpy and the
# command line's --help must not (benchmarks/bench_cli_startup.py); tests/hostile checks they agree
MAX_SIGMA = 1e4
DT_RANGE = (1e-6, 1e3)
SCALE_RANGE = (1e-6, 1e3)
MAX_SEED = 2**63 - 1
MAX_STEPS = 2_000_000
MAX_PARTICLES = 100_000
MAX_WORKERS = 1024


def _int(text: str) -> int:
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"invalid int value: {text!r}") from None


def _float(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"invalid float value: {text!r}") from None
    if not math.isfinite(v):
        raise argparse.ArgumentTypeError(f"must be finite, got {text!r}")
    return v


def seed(text: str) -> int:
    v = _int(text)
    if not 0 <= v <= MAX_SEED:
        raise argparse.ArgumentTypeError(f"must be in 0..2^63-1, got {v}")
    return v


def int_range(lo: int, hi: int | None = None):
    def parse(text: str) -> int:
        v = _int(text)
        if v < lo or (hi is not None and v > hi):
            raise argparse.ArgumentTypeError(f"must be in {lo}..{hi}, got {v}" if hi is not None else
                                             f"must be >= {lo}, got {v}")
        return v
    return parse


def float_range(lo: float, hi: float | None = None, *, open_lo: bool = False):
    def parse(text: str) -> float:
        v = _float(text)
        if v < lo or (open_lo and v == lo) or (hi is not None and v > hi):
            lo_s = f"> {lo:g}" if open_lo else f">= {lo:g}"
            raise argparse.ArgumentTypeError(f"must be {lo_s}" + (f" and <= {hi:g}" if hi is not None else "") +
                                             f", got {text}")
        return v
    return parse


scale = float_range(SCALE_RANGE[0], SCALE_RANGE[1])
sigma = float_range(0.0, MAX_SIGMA, open_lo=True)
positive = float_range(0.0, open_lo=True)
non_negative = float_range(0.0)
workers = int_range(1, MAX_WORKERS)
share = float_range(0.0, 1.0)


def add_force(p) -> None:
    p.add_argument("--force", action="store_true",
                   help="replace an existing output file that this suite did not write (never an input, a "
                        "symlink or a device)")


def add_allow_large(p, what: str) -> None:
    p.add_argument("--allow-large", action="store_true", help=f"lift the size limit of {what}")
