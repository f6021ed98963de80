"""Documented bounds on what the suite accepts (one home).

Finite but physically absurd values are refused by validation with these bounds, so that nothing
overflows later in an estimator (a sigma of 1e300 squares to inf; a control of 1e308 integrates to
inf). The bounds are far beyond any real vehicle, sensor or course, and far below where float64
arithmetic (squares, covariance propagation over a million steps) loses its range.

==========================  ===========  ===================================================
bound                       value        applies to
==========================  ===========  ===================================================
``MAX_COORDINATE``          1e7 m        course landmarks and waypoints, log ``landmarks`` and
                                         ``true_poses`` x, y, MRCLAM positions (10 000 km)
``MAX_RANGE``               1e6 m        sensor ``max_range``; measured ranges
``MAX_CONTROL``             1e4          |controls|, |true_controls| (m/s; rad or rad/s)
``MAX_SIGMA``               1e4          every noise sigma (m/s, rad or rad/s, m, rad)
``MIN_ASSUMED_SIGMA``       1e-9         assumed (told) sigmas: below it a covariance is singular
``DT_RANGE``                1e-6..1e3 s  the control step ``dt``
``MAX_WHEELBASE``           1e3 m        the bicycle model's wheelbase
``MAX_OBSERVE_EVERY``       1e6          control steps between scans (``observe_every``)
``SCALE_RANGE``             1e-6..1e3    regime ``motion_scale``, ``sensor_scale``, ``inflation``
``MAX_ID``                  2^63 - 1     landmark ids (int64; a uint64 id above it is refused)
``MAX_SEED``                2^63 - 1     seeds (non-negative)
==========================  ===========  ===================================================

Sizes a user controls (loops, particles, seeds of a sweep, MRCLAM steps) are capped up front where
they are given (the command line, the sweep file); see ``validation/cli/_limits.py``.
"""

from __future__ import annotations

MAX_COORDINATE = 1e7
MAX_RANGE = 1e6
MAX_CONTROL = 1e4
MAX_SIGMA = 1e4
MIN_ASSUMED_SIGMA = 1e-9
DT_RANGE = (1e-6, 1e3)
MAX_WHEELBASE = 1e3
MAX_OBSERVE_EVERY = 1_000_000
SCALE_RANGE = (1e-6, 1e3)
MAX_ID = 2**63 - 1
MAX_SEED = 2**63 - 1
#: Control steps a loader or the simulator may produce unless told otherwise (about 28 h at 0.05 s;
#: MRCLAM Dataset 6 at the default 0.02 s step is 44 000 steps). About 0.2 KB per step in memory.
MAX_STEPS = 2_000_000
#: Particles of one FastSLAM run (``--particles``, a sweep's ``n_particles``) unless told otherwise.
MAX_PARTICLES = 100_000
#: Seeds of one sweep, and tasks (seeds x regimes x estimator configurations) of one sweep, unless
#: told otherwise (``sweep --allow-large``): planning holds every task in memory.
MAX_SWEEP_SEEDS = 10_000
MAX_SWEEP_TASKS = 200_000
#: False returns per scan (a regime's ``clutter``): each scan draws this many on average.
MAX_CLUTTER = 1_000
#: Additional iSAM2 iterations after each epoch's update (the smoother's ``extra_updates``).
MAX_EXTRA_UPDATES = 1_000
#: Trajectory files of other tools (TUM, KITTI, times): bytes and rows read (about 0.3 KB of memory a
#: row while reading; a million rows is about 3 h of poses at 100 Hz).
MAX_TRAJECTORY_BYTES = 128 << 20
MAX_TRAJECTORY_ROWS = 1_000_000
#: Text inputs: course JSON files, sweep TOML files, data-cache manifests.
MAX_TEXT_INPUT_BYTES = 64 << 20
#: A rotation given by another tool: |norm(q) - 1| of a quaternion, max |R^T R - I| of a matrix.
ROTATION_TOLERANCE = 1e-3


def ids_out_of_range(a):
    """Index of the first integer id outside int64 (a uint64 >= 2^63), or None."""
    import numpy as np

    a = np.asarray(a)
    if a.dtype.kind == "u" and a.dtype.itemsize >= 8 and a.size:
        bad = np.flatnonzero(a > np.uint64(MAX_ID))
        if bad.size:
            return int(bad[0])
    return None
