"""Any program as an estimator: the open log format it reads, the estimate files it writes, and the
``external`` estimator that runs it.

The open log format (``fastslam-bench export LOG --format open -o DIR``, and what the ``external``
estimator hands its program), language-neutral and documented in docs/plugins.md:

* ``header.json``: ``schema`` ("fastslam-bench.open-log"), ``version``, ``course`` (its name),
  ``vehicle`` (the motion model and its constants), ``controls`` (the control's column names),
  ``sensor`` (range, field of view, scan interval), ``assumed_noise`` (the noise the estimator is told),
  ``start_pose`` (the known start), ``n_steps``, ``dt`` and ``association`` ("known": the landmark ids
  of the observations are given, -1 for a false return; "hidden": every landmark is -1);
* ``controls.csv``: ``step`` (0..n_steps-1, the control applied from pose k to pose k+1), then the
  control's named columns (bicycle: speed, steering; unicycle: speed, turn_rate; se2_increment: dx, dy,
  dtheta and the assumed covariance's upper triangle cxx, cxy, cxt, cyy, cyt, ctt);
* ``observations.csv``: ``step,range,bearing,landmark``;
* ``epochs.csv``: ``step``, the steps at which a pose estimate is expected.

No truth reaches the program: true poses, true landmarks, true controls, the true noise, the regime
and the simulation seed (which would let a program simulate the truth again) are never written.

The program writes ``{out}/poses.csv`` (``step,x,y,theta``, optionally ``cxx,cxy,cxt,cyy,cyt,ctt``: the
pose covariance's upper triangle), one row per epoch step, and optionally ``{out}/landmarks.csv``
(``id,x,y``, optionally ``cxx,cxy,cyy``). :func:`read_estimate` reads them into an ordinary
:class:`datasets.Estimate` (a missing covariance is NaN: its NEES is undefined); a file that does not
parse is one :class:`datasets.errors.EstimateFormatError` naming the file, column and row.
"""

from __future__ import annotations

import contextlib
import csv
import json
import math
import os
import shutil
import signal
import subprocess
import tempfile
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from datasets import Estimate, Log
from datasets.angles import wrap_angle
from datasets.errors import BenchError, ConfigError, EstimateFormatError

OPEN_SCHEMA = "fastslam-bench.open-log"
OPEN_VERSION = 1
CONTROL_COLUMNS = {"bicycle": ("speed", "steering"), "unicycle": ("speed", "turn_rate"),
                   "se2_increment": ("dx", "dy", "dtheta")}
POSE_COV = ("cxx", "cxy", "cxt", "cyy", "cyt", "ctt")
LANDMARK_COV = ("cxx", "cxy", "cyy")
#: the largest estimate file read (bytes): a program that writes more is refused, named
MAX_OUTPUT_BYTES = 256 << 20
ASSOCIATION = ("known", "hidden")


def _num(x) -> str:
    return repr(float(x))


def _write_csv(path: Path, columns, rows) -> None:
    with open(path, "w", newline="") as f:
        w = csv.writer(f, lineterminator="\n")
        w.writerow(columns)
        w.writerows(rows)


def write_open(log: Log, out_dir, association: str = "known") -> Path:
    """Write ``log`` in the open format into ``out_dir`` (created); nothing of its truth is written."""
    if association not in ASSOCIATION:
        raise ConfigError(f"must be one of {', '.join(ASSOCIATION)}, got {association!r}", field="association")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    vehicle = dict(log.header["vehicle"])
    model = vehicle.get("model", "bicycle")
    names = list(CONTROL_COLUMNS.get(model, [f"u{i}" for i in range(log.controls.shape[1])]))
    iu = np.triu_indices(3)
    with_cov = log.control_cov is not None and log.control_cov.ndim == 3
    if with_cov:
        names += list(POSE_COV)
    header = {"schema": OPEN_SCHEMA, "version": OPEN_VERSION, "course": log.header.get("course"),
              "vehicle": vehicle, "controls": names, "sensor": log.header["sensor"],
              "assumed_noise": log.header["assumed_noise"], "start_pose": [float(v) for v in log.start_pose],
              "n_steps": log.n_steps, "dt": log.dt, "association": association}
    (out / "header.json").write_text(json.dumps(header, indent=1) + "\n")
    rows = []
    for k in range(log.n_steps):
        row = [k, *map(_num, log.controls[k])]
        if with_cov:
            row += [_num(v) for v in log.control_cov[k][iu]]
        rows.append(row)
    _write_csv(out / "controls.csv", ["step", *names], rows)
    lm = np.asarray(log.obs_landmark) if association == "known" else np.full(len(log.obs_step), -1)
    _write_csv(out / "observations.csv", ["step", "range", "bearing", "landmark"],
               ([int(s), _num(r), _num(b), int(i)] for s, r, b, i in
                zip(log.obs_step, log.obs_range, log.obs_bearing, lm, strict=True)))
    _write_csv(out / "epochs.csv", ["step"], ([int(k)] for k in log.epochs))
    return out


def _read_table(path: Path, required, optional):
    """(column names, float rows) of a CSV file; EstimateFormatError naming file, column and row."""
    try:
        size = path.stat().st_size
    except FileNotFoundError:
        raise EstimateFormatError("the program wrote no such file", path=path) from None
    if size > MAX_OUTPUT_BYTES:
        raise EstimateFormatError(f"{size} bytes is above the limit of {MAX_OUTPUT_BYTES}", path=path)
    try:
        with open(path, newline="") as f:
            rows = list(csv.reader(f))
    except (UnicodeDecodeError, csv.Error) as e:
        raise EstimateFormatError(f"not a CSV text file ({type(e).__name__})", path=path) from None
    if not rows:
        raise EstimateFormatError("empty (a header line is needed)", path=path)
    head = [c.strip() for c in rows[0]]
    if head[:len(required)] != list(required) or head[len(required):] not in ([], list(optional)):
        raise EstimateFormatError(f"header must be {','.join(required)} (optionally then {','.join(optional)}), "
                                  f"got {','.join(head)[:200]}", path=path)
    out = []
    for i, row in enumerate(rows[1:], start=2):
        if not row:
            continue
        if len(row) != len(head):
            raise EstimateFormatError(f"{len(row)} values, the header has {len(head)}", path=path, record=i)
        try:
            vals = [float(v) for v in row]
        except ValueError:
            bad = next(j for j, v in enumerate(row) if not _is_float(v))
            raise EstimateFormatError(f"not a number: {row[bad][:40]!r}", path=path, field=head[bad],
                                      record=i) from None
        out.append(vals)
    return head, np.array(out, dtype=float).reshape(len(out), len(head))


def _is_float(v) -> bool:
    try:
        float(v)
    except ValueError:
        return False
    return True


def _integers(col, path, name, first_row=2):
    ok = np.isfinite(col) & (col == np.round(col)) & (np.abs(col) < 2.0**62)
    if not ok.all():
        i = int(np.flatnonzero(~ok)[0])
        raise EstimateFormatError(f"must be an integer, got {col[i]!r}", path=path, field=name, record=i + first_row)
    return col.astype(np.int64)


def _sym(up: np.ndarray, n: int) -> np.ndarray:
    """(K, n*(n+1)/2) upper triangles -> (K, n, n) symmetric matrices."""
    m = np.zeros((len(up), n, n))
    iu = np.triu_indices(n)
    m[:, iu[0], iu[1]] = up
    m[:, iu[1], iu[0]] = up
    return m


def read_estimate(out_dir, log: Log, estimator: str = "external", config: dict | None = None) -> Estimate:
    """The estimate a program wrote into ``out_dir`` for ``log`` (validated; see the module)."""
    out = Path(out_dir)
    path = out / "poses.csv"
    head, a = _read_table(path, ("step", "x", "y", "theta"), POSE_COV)
    steps = _integers(a[:, 0], path, "step")
    epochs = np.asarray(log.epochs)
    if len(steps) != len(epochs) or not np.array_equal(np.sort(steps), epochs):
        extra = sorted(set(steps.tolist()) - set(epochs.tolist()))
        missing = sorted(set(epochs.tolist()) - set(steps.tolist()))
        dup = len(steps) != len(set(steps.tolist()))
        why = (f"step {extra[0]} is not an epoch (epochs.csv)" if extra else
               f"step {missing[0]} of epochs.csv is missing ({len(missing)} missing)" if missing else
               "a step is given twice" if dup else "the steps differ from epochs.csv")
        raise EstimateFormatError(why, path=path, field="step")
    order = np.argsort(steps, kind="stable")
    a = a[order]
    pose = a[:, 1:4].copy()
    pose[:, 2] = wrap_angle(pose[:, 2])
    cov = _sym(a[:, 4:10], 3) if len(head) > 4 else np.full((len(a), 3, 3), np.nan)
    ids, lm, lcov = np.zeros(0, np.int64), np.zeros((0, 2)), np.zeros((0, 2, 2))
    lpath = out / "landmarks.csv"
    if lpath.exists():
        lhead, b = _read_table(lpath, ("id", "x", "y"), LANDMARK_COV)
        ids = _integers(b[:, 0], lpath, "id")
        if len(set(ids.tolist())) != len(ids):
            raise EstimateFormatError("a landmark id is given twice", path=lpath, field="id")
        lm = b[:, 1:3].copy()
        lcov = _sym(b[:, 3:6], 2) if len(lhead) > 3 else np.full((len(b), 2, 2), np.nan)
    return Estimate(estimator=estimator, config=dict(config or {}), log_sha256=log.sha256, epochs=epochs.copy(),
                    pose_mean=pose, pose_cov=cov, landmark_ids=ids, landmark_mean=lm, landmark_cov=lcov,
                    ess=np.ones(len(epochs)))


# ------------------------------------------------------------------------------------ the estimator


class ExternalFailure(BenchError):
    """The external program failed (exit status, timeout, an output that does not parse); ``resources``
    holds what was measured of its run (row columns)."""

    def __init__(self, message: str, resources: dict | None = None):
        super().__init__(message)
        self.resources = dict(resources or {})


def _rss_mb(pid: int) -> float:
    """Resident memory of process ``pid`` (Linux /proc), in MB; 0 if it is gone."""
    try:
        with open(f"/proc/{pid}/statm") as f:
            return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / (1 << 20)
    except (OSError, IndexError, ValueError):
        return 0.0


def _tree_rss_mb(pgid: int) -> float:
    """Summed resident memory of every process in process group ``pgid`` (Linux /proc), in MB; the
    program runs in its own session, so the group is its process tree (unless a descendant leaves it)."""
    total = 0
    page = os.sysconf("SC_PAGE_SIZE")
    for d in os.listdir("/proc"):
        if not d.isdigit():
            continue
        try:
            with open(f"/proc/{d}/stat") as f:
                fields = f.read().rsplit(")", 1)[1].split()
        except (OSError, IndexError):
            continue
        if len(fields) > 21 and int(fields[2]) == pgid:  # fields[2] = pgrp, fields[21] = rss (pages)
            total += int(fields[21]) * page
    return total / (1 << 20)


def _last_line(path: Path) -> str:
    try:
        lines = [ln.strip() for ln in path.read_text(errors="replace").splitlines() if ln.strip()]
    except OSError:
        return ""
    return lines[-1][:300] if lines else ""


@dataclass(frozen=True)
class External:
    """Run a program on the log in the open format and read its estimate back.

    ``command``: the program and its arguments, run in the working directory of the sweep (relative
    paths are taken from there); ``{log}`` is replaced by the open-format log directory,
    ``{out}`` by the directory it writes its estimate into, ``{seed}`` by an integer drawn from the run's
    random stream. ``timeout_s``: wall-clock limit (the process group is killed). ``memory_mb``: the
    address-space limit of the program (``RLIMIT_AS``; 0: none). ``association``: whether the
    observations' landmark ids are given ("known") or hidden.
    """

    command: tuple = ()
    timeout_s: float = 600.0
    memory_mb: float = 0.0
    association: str = "known"

    def __post_init__(self):
        cmd = self.command
        if isinstance(cmd, str) or not isinstance(cmd, list | tuple) or not cmd or not all(
                isinstance(c, str) and c for c in cmd):
            raise ValueError(f"command must be a non-empty list of strings, got {cmd!r}")
        object.__setattr__(self, "command", tuple(cmd))
        for key, low in (("timeout_s", 0.0), ("memory_mb", -1.0)):
            v = getattr(self, key)
            if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v) or v <= low:
                raise ValueError(f"{key} must be a {'positive' if low == 0 else 'non-negative'} number, got {v!r}")
        if self.association not in ASSOCIATION:
            raise ValueError(f"association must be one of {', '.join(ASSOCIATION)}, got {self.association!r}")

    def run(self, log: Log, rng: np.random.Generator) -> Estimate:
        work = Path(tempfile.mkdtemp(prefix="fastslam-bench-external-"))
        try:
            return self._run(log, rng, work)
        finally:
            shutil.rmtree(work, ignore_errors=True)

    def _run(self, log: Log, rng, work: Path) -> Estimate:
        log_dir, out_dir, err_path = work / "log", work / "out", work / "stderr.txt"
        write_open(log, log_dir, self.association)
        out_dir.mkdir()
        seed = int(rng.integers(0, 2**31 - 1))
        try:
            cmd = [c.format(log=log_dir, out=out_dir, seed=seed) for c in self.command]
        except (KeyError, IndexError, ValueError) as e:
            raise ConfigError(f"command placeholder {e} (known: {{log}}, {{out}}, {{seed}})",
                              field="command") from None
        limit = int(self.memory_mb * (1 << 20)) if self.memory_mb else None

        t0 = time.perf_counter()
        peak, timed_out = 0.0, False
        with open(err_path, "wb") as err:
            try:
                proc = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=err,
                                        start_new_session=True)
            except OSError as e:
                raise ExternalFailure(f"cannot start {cmd[0]!r}: {e.strerror or e}") from None
            if limit:  # set from outside (prlimit): a preexec_fn is unsafe in a threaded worker (dask)
                import resource

                with contextlib.suppress(ProcessLookupError):
                    resource.prlimit(proc.pid, resource.RLIMIT_AS, (limit, limit))
            peak = _rss_mb(proc.pid)  # at once (one file): Popen returns once the program is exec'd
            while True:
                peak = max(peak, _tree_rss_mb(proc.pid))
                if os.waitid(os.P_PID, proc.pid, os.WEXITED | os.WNOHANG | os.WNOWAIT) is not None:
                    break  # exited (not reaped yet)
                elapsed = time.perf_counter() - t0
                if elapsed > self.timeout_s:
                    timed_out = True
                    with contextlib.suppress(ProcessLookupError):
                        os.killpg(proc.pid, signal.SIGKILL)
                    break
                time.sleep(0.005 if elapsed < 0.2 else 0.02)
            rc = proc.wait()
        # the rusage of an exec'd child counts the parent's image before the exec: only samples say it
        peak = peak if peak > 0 else math.nan
        wall = time.perf_counter() - t0
        resources = {"wall_time_s": wall, "peak_rss_mb": peak}
        last = _last_line(err_path)
        tail = f": {last}" if last else ""
        if timed_out:
            raise ExternalFailure(f"external program timed out after {self.timeout_s:g} s{tail}", resources)
        if rc != 0:
            how = f"killed by signal {-rc}" if rc < 0 else f"exited with status {rc}"
            raise ExternalFailure(f"external program {how}{tail}", resources)
        try:
            est = read_estimate(out_dir, log, "external", asdict(self))
        except EstimateFormatError as e:
            why = str(e).replace(f"{out_dir}{os.sep}", "")  # name the file as the program knows it
            raise ExternalFailure(f"external program's output does not parse: {why}", resources) from None
        return est.replace(wall_time_s=wall, info={"process_tree": {"peak_rss_mb": peak}})
