"""Monte Carlo sweeps: a TOML file (or a named profile) -> trials x estimator configs -> the store.


Sweep file (every key optional unless marked; unknown keys are refused, named)::

    name = "ci"                 # default: the file's stem
    description = "..."         # free text, ignored
    course = "default"          # built-in course name or a .json/.mat file; CLI --course overrides
    loops = 1
    seeds = 10                  # seed indices 0..seeds-1
    root_seed = 20261213        # default 0
    divergence_threshold = 10.0 # metres: a run whose position error exceeds it at any epoch (or whose
                                # output is non-finite) is diverged
    relative_divergence = 10.0  # judging only (no run changes, not hashed): a run is relatively diverged
                                # when its maximum position error exceeds k x the smoother's on its log
    keep_estimates = "first"    # "first" (seed index 0 of every regime) | "all" | "none"
    [source]                    # optional, default kind = "simulated"
    kind = "simulated"          # or "mrclam": data = DIR (CLI --data overrides), robots = [1, ..., 5],
                                # start = 0.0, duration = seconds (default: to the end);
                                # or "victoria": start, duration = steps, noise = "conditional" (the
                                # loader's default) | "calibrated" | "file" | "floor" | "turn",
                                # observation_noise = "gtsam" | "propagated" (with noise file, floor or
                                # turn only), odometry_inflation = 1.0 (no truth: judged
                                # against the smoother's estimate, made with the log)
    [[regimes]]                 # required for simulated sources, refused for mrclam and victoria
    name = "nominal"            # a built-in regime (optionally with inflation = F) ...
    [[regimes]]
    name = "motion_x2"          # ... or inline: motion_scale, sensor_scale, inflation (default 1 each)
    motion_scale = 2.0
    [[estimators]]              # required, at least one
    name = "fastslam2"          # a built-in or plugin name, or module:Class (docs/plugins.md)
    n_particles = [1, 100]      # a list is a grid axis; a scalar is fixed; keys are config fields
    weighting = ["marginal", "ratio"]
    regimes = ["nominal"]       # optional: only these regimes (default all)
    label = "fs2"               # optional label prefix (default: the estimator name, or the class of a spec)
    [[estimators]]
    name = "external"           # any program: command = ["./my_slam", "{log}", "{out}"], timeout_s,
                                # memory_mb (a list of strings is the command, not a grid axis)

File paths (course, data) are taken relative to the working directory if they exist there, else
relative to the sweep file's directory.

Labels: the prefix, then ``M<n>`` for ``n_particles`` (grid or fixed), then one token per other grid
axis (the value for strings, ``<key><value>`` otherwise), joined by "-": ``fastslam2-M100-marginal``.
Labels must be unique in a sweep (give ``label`` to tell apart entries that would collide).

Trials and seeds (docs/architecture.md, "5. Sweeps and seeds"). The trials are the source kind's
(:mod:`validation.sources`, which gives the index rule); for a simulated source trial index
``i = seed_index * n_regimes + r`` (r = the regime's position), so adding seeds keeps every existing
trial; regimes given ``block = b > 0`` get ``i = b * REGIME_BLOCK_STRIDE + seed_index * n_b + r_b``
(their own index space), so appending a block of regimes keeps every existing trial too. Its log is
simulated from ``np.random.default_rng(SeedSequence(root_seed, spawn_key=(i,)))``. An estimator config
with ``h = config_hash(name, full config)`` draws from ``SeedSequence(root_seed, spawn_key=(i, h1, h2))``
where h1, h2 are the first two 32-bit words of h. Neither depends on what else the sweep holds.
For ``kind = "mrclam"`` the "regimes" are the robots (regime = "robot<N>"), every seed index of a
robot uses that robot's one log, and seeds vary only the estimators' streams. For ``kind =
"victoria"`` there is one log (regime "victoria"); it has no ground truth, so every metric is
relative to the GTSAM smoother's estimate on it (validation.metrics.reference_view; the
smoother's own row is then zero error by construction).

Regimes and estimators are resolved once, when the file is parsed: each regime is a
:class:`datasets.world.Regime` and each estimator configuration an instance of its class; the sweep's
hash is computed from them and the workers receive them as they are.

A task = one estimator config on one trial. The sweep first makes the missing logs, then runs the
missing estimator tasks; each writes its result file atomically (:mod:`validation.rundir.store`).
Re-running on the same directory resumes; a directory holding a different sweep (config hash) is refused.

The package, in the order the data flows: :mod:`.config` (the file's schema and parsing),
:mod:`.plan` (trials, seeds, labels), :mod:`.tasks` (what a worker runs: frozen job dataclasses),
:mod:`.executors` (where they run), :mod:`.calibration` (the workload timed on every worker),
:mod:`.progress` and :mod:`.run` (orchestration); the directory they write is :mod:`validation.rundir`.
"""

from .config import EstimatorSpec, SweepConfig, load_sweep, parse_sweep
from .plan import Task, Trial, estimator_seed, log_seed, plan, rng_from
from .progress import Progress
from .run import Summary, load_config_for, run_sweep
from .tasks import EstimatorJob, LogJob, estimator_task, make_log_task

__all__ = ["EstimatorJob", "EstimatorSpec", "LogJob", "Progress", "Summary", "SweepConfig", "Task",
           "Trial", "estimator_seed", "estimator_task", "load_config_for", "load_sweep", "log_seed", "make_log_task",
           "parse_sweep", "plan", "rng_from", "run_sweep"]
