"""A generator of hostile inputs for the command line (issue 14), and the judge of what it did.

Every case builds its own files in an empty directory and returns the command line to run. The
expected behaviour of every case is a refusal: exit status 2, exactly one line on stderr, no
traceback, nothing written, every file of the directory untouched (names, kinds, bytes). Cases
marked ``resource`` are run in a forked child process under a memory limit (RLIMIT_AS) and a timeout
(:func:`run_limited`).

Run as a script to print the table of outcomes by category against whatever code is first on
``PYTHONPATH`` (used for the before/after table of issue 14):

    PYTHONPATH=<tree> python tests/hostile/hostile_cases.py [--no-resource] [--skip-destructive]
"""

from __future__ import annotations

import contextlib
import hashlib
import io
import json
import math
import os
import resource as _resource
import shutil
import stat
import struct
import sys
import tempfile
import traceback
import zipfile
from collections import Counter, defaultdict
from dataclasses import dataclass
from pathlib import Path

import numpy as np

MEMORY_LIMIT = 1536 << 20  # bytes by which a resource case's address space may grow
TIMEOUT_S = 60.0

# ------------------------------------------------------------------------------------ fixtures


def tiny_course_dict() -> dict:
    wp = [[20.0, 0.0], [20.0, 15.0], [0.0, 15.0]]
    lm = [[5.0, -4.0], [15.0, 4.0], [24.0, 8.0], [16.0, 19.0], [4.0, 11.0], [-4.0, 6.0]]
    return {"name": "tiny", "landmarks": lm, "waypoints": wp, "landmark_ids": list(range(10, 16))}


class Fixtures:
    """Valid files every case starts from: a course, a log, an estimate of it, an MRCLAM directory."""

    def __init__(self, root: Path):
        from validation.cli import main

        self.root = Path(root)
        self.root.mkdir(parents=True, exist_ok=True)
        self.course = self.root / "course.json"
        self.course.write_text(json.dumps(tiny_course_dict()))
        self.log = self.root / "log.npz"
        self.est = self.root / "est.npz"
        with contextlib.redirect_stdout(io.StringIO()):
            assert main(["simulate", "--course", str(self.course), "--seed", "1", "-o", str(self.log)]) == 0
            assert main(["run", "deadreckoning", str(self.log), "-o", str(self.est)]) == 0
        self.mrclam = write_mrclam(self.root / "MRCLAM_Tiny")
        with np.load(self.log) as z:
            self.log_arrays = {k: z[k] for k in z.files}
        with np.load(self.est) as z:
            self.est_arrays = {k: z[k] for k in z.files}

    @property
    def sweep(self) -> Path:
        """A finished tiny sweep directory (2 seeds x 2 regimes x dead reckoning), made on first use."""
        d = self.root / "sweep"
        if not (d / "runs.parquet").exists():
            from validation.cli import main

            self.sweep_toml.write_text(SWEEP_TOML.format(course=self.course))
            with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
                assert main(["sweep", str(self.sweep_toml), "--workers", "1", "--no-progress", "-o", str(d)]) == 0
        return d

    @property
    def history(self) -> Path:
        """A history database holding the fixture sweep (and its lock file), made on first use."""
        db = self.root / "history.duckdb"
        if not db.exists():
            from validation.cli import main

            with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
                assert main(["history", "add", str(self.sweep), "--db", str(db)]) == 0
        return db

    @property
    def sweep_toml(self) -> Path:
        return self.root / "tiny_sweep.toml"

    def log_header(self) -> dict:
        return json.loads(str(self.log_arrays["header"][()]))

    def est_header(self) -> dict:
        return json.loads(str(self.est_arrays["header"][()]))


SWEEP_TOML = """name = "tiny"
course = "{course}"
seeds = 2
keep_estimates = "none"

[[regimes]]
name = "nominal"

[[regimes]]
name = "shaky"
motion_scale = 2.0

[[estimators]]
name = "deadreckoning"
"""

MRCLAM_T0 = 1248444000.0
MRCLAM_LANDMARKS = {6: (2.0, 1.0), 7: (3.0, -1.0), 8: (4.0, 0.5)}
MRCLAM_BARCODES = {1: 5, 2: 14, 3: 41, 4: 32, 5: 23, 6: 63, 7: 81, 8: 7}


def write_mrclam(d: Path, duration: float = 12.0) -> Path:
    """A tiny MRCLAM-like directory: robot 1 drives straight along +x at 0.05 m/s."""
    d.mkdir(parents=True, exist_ok=True)
    (d / "Barcodes.dat").write_text("# subject barcode\n" + "".join(f"{s} {c}\n" for s, c in MRCLAM_BARCODES.items()))
    (d / "Landmark_Groundtruth.dat").write_text(
        "# subject x y sx sy\n" + "".join(f"{s} {x} {y} 0.001 0.001\n" for s, (x, y) in MRCLAM_LANDMARKS.items()))
    t = np.arange(0.0, duration, 0.01)
    (d / "Robot1_Odometry.dat").write_text("# t v w\n" + "".join(f"{MRCLAM_T0 + ti:.3f} 0.05 0.0\n" for ti in t))
    tg = np.arange(0.0, duration, 0.02)
    (d / "Robot1_Groundtruth.dat").write_text(
        "# t x y h\n" + "".join(f"{MRCLAM_T0 + ti:.3f} {0.05 * ti:.6f} 0.0 0.0\n" for ti in tg))
    rows = []
    for ti in np.arange(0.5, duration - 0.5, 0.25):
        x = 0.05 * ti
        for s, (lx, ly) in MRCLAM_LANDMARKS.items():
            rows.append(f"{MRCLAM_T0 + ti:.3f} {MRCLAM_BARCODES[s]} {math.hypot(lx - x, ly):.6f} "
                        f"{math.atan2(ly, lx - x):.6f}\n")
    (d / "Robot1_Measurement.dat").write_text("# t barcode r b\n" + "".join(rows))
    return d


# ---------------------------------------------------------------------------------- npz builders


def npy_bytes(a) -> bytes:
    buf = io.BytesIO()
    np.lib.format.write_array(buf, np.asarray(a), allow_pickle=False)
    return buf.getvalue()


def write_zip(path: Path, members: dict, method=zipfile.ZIP_STORED) -> Path:
    """An .npz from ``{name: bytes or array}`` (bytes are written as they are)."""
    with zipfile.ZipFile(path, "w", compression=method) as zf:
        for name, data in members.items():
            zf.writestr(name if name.endswith(".npy") else name + ".npy",
                        data if isinstance(data, bytes) else npy_bytes(data))
    return path


def write_arrays(path: Path, arrays: dict) -> Path:
    """Arrays written as they are (np.savez: no validation)."""
    with open(path, "wb") as f:
        np.savez(f, **arrays)
    return path


def with_header(arrays: dict, header) -> dict:
    text = header if isinstance(header, str) else json.dumps(header)
    return {**arrays, "header": np.array(text)}


def patch_central(data: bytes, offset: int, fmt: str, value, which: int = 0) -> bytes:
    """Overwrite a field of the ``which``-th central directory entry (PK\\x01\\x02)."""
    return _patch_record(data, b"PK\x01\x02", offset, fmt, value, which)


def patch_local(data: bytes, offset: int, fmt: str, value, which: int = 0) -> bytes:
    """Overwrite a field of the ``which``-th local file header (PK\\x03\\x04)."""
    return _patch_record(data, b"PK\x03\x04", offset, fmt, value, which)


def _patch_record(data: bytes, signature: bytes, offset: int, fmt: str, value, which: int) -> bytes:
    pos = -1
    for _ in range(which + 1):
        pos = data.index(signature, pos + 1)
    b = bytearray(data)
    struct.pack_into(fmt, b, pos + offset, value)
    return bytes(b)


def huge_shape_member(shape, dtype="<f8", payload=b"\0" * 64) -> bytes:
    buf = io.BytesIO()
    np.lib.format.write_array_header_1_0(buf, {"descr": dtype, "fortran_order": False, "shape": tuple(shape)})
    return buf.getvalue() + payload


def deflate_bomb(path: Path, n_bytes: int, name="controls.npy", others=None) -> Path:
    """A deflated member whose array of zeros inflates to ``n_bytes`` (a few MB on disk)."""
    n = n_bytes // 16
    with zipfile.ZipFile(path, "w", compression=zipfile.ZIP_DEFLATED) as zf:
        for k, v in (others or {}).items():
            zf.writestr(k + ".npy", npy_bytes(v))
        with zf.open(name, "w", force_zip64=True) as f:
            hdr = io.BytesIO()
            np.lib.format.write_array_header_1_0(hdr, {"descr": "<f8", "fortran_order": False, "shape": (n, 2)})
            f.write(hdr.getvalue())
            chunk = b"\0" * (1 << 24)
            left = n * 16
            while left > 0:
                f.write(chunk[: min(left, len(chunk))])
                left -= len(chunk)
    return path


# --------------------------------------------------------------------------------------- cases


@dataclass(eq=False)
class Case:
    category: str
    name: str
    make: object  # (dir, fixtures) -> argv
    resource: bool = False
    destructive_before: bool = False  # replaced a device on the code before issue 14: never run there
    slow: bool = False  # takes long to build (the 3 GB deflate bomb): only in the slow profile

    @property
    def id(self) -> str:
        return f"{self.category}:{self.name}"


CASES: list[Case] = []


def case(category, name, **kw):
    def deco(fn):
        CASES.append(Case(category, name, fn, **kw))
        return fn
    return deco


def _log_cmd(d: Path, path: Path) -> list[str]:
    return ["info", str(path)]


def _est_cmd(d: Path, fx: Fixtures, path: Path) -> list[str]:
    log = d / "log.npz"
    shutil.copy(fx.log, log)
    return ["metrics", str(log), str(path)]


# --- 1. the npz reader: corrupted zip directories and members, for logs (info) and estimates (metrics)

def _npz_variants():
    def central_version(data):
        return patch_central(data, 6, "<H", 0xFF)

    def central_method(data):
        return patch_central(data, 10, "<H", 99)

    def central_strong(data):
        return patch_central(data, 8, "<H", 0x41)

    def central_encrypted(data):
        return patch_central(data, 8, "<H", 0x01)

    def central_patched(data):
        return patch_central(data, 8, "<H", 0x20)

    def central_deflate_flag(data):
        return patch_central(data, 10, "<H", 8)

    def central_usize(data):
        return patch_central(data, 24, "<I", 0x7FFFFFFF)

    def central_csize(data):
        return patch_central(data, 20, "<I", 0x7FFFFFFF)

    def central_offset(data):
        return patch_central(data, 42, "<I", 0x7FFFFFF0)

    def local_name_len(data):
        return patch_local(data, 26, "<H", 0xFFFF)

    def local_method(data):
        return patch_local(data, 8, "<H", 12)

    def truncated_half(data):
        return data[: len(data) // 2]

    def truncated_tail(data):
        return data[:-10]

    def no_eocd(data):
        i = data.rindex(b"PK\x05\x06")
        return data[:i] + b"XX" + data[i + 2:]

    def empty(data):
        return b""

    def garbage(data):
        return bytes(range(256)) * 4

    def text(data):
        return b"this is not an archive\n"

    return {
        "zip file version 25.5 (central directory)": central_version,
        "compression method 99 (central directory)": central_method,
        "strong encryption flag": central_strong,
        "encryption flag": central_encrypted,
        "compressed patched data flag": central_patched,
        "deflate method on stored data": central_deflate_flag,
        "uncompressed size 2 GB (central directory)": central_usize,
        "compressed size 2 GB (central directory)": central_csize,
        "member offset beyond the file": central_offset,
        "local header name length 65535": local_name_len,
        "local header compression method 12": local_method,
        "truncated to half": truncated_half,
        "last 10 bytes cut": truncated_tail,
        "end of central directory destroyed": no_eocd,
        "empty file": empty,
        "random bytes": garbage,
        "a text file": text,
    }


for _kind in ("log", "estimate"):
    for _vname, _fn in _npz_variants().items():
        def _make(d, fx, kind=_kind, fn=_fn):
            src = fx.log if kind == "log" else fx.est
            p = d / f"bad_{kind}.npz"
            p.write_bytes(fn(src.read_bytes()))
            return _log_cmd(d, p) if kind == "log" else _est_cmd(d, fx, p)
        CASES.append(Case(f"npz container ({_kind})", _vname, _make))


def _member_cases(kind):
    def arrays(fx):
        return dict(fx.log_arrays if kind == "log" else fx.est_arrays)

    def cmd(d, fx, p):
        return _log_cmd(d, p) if kind == "log" else _est_cmd(d, fx, p)

    cat = f"npz members ({kind})"
    big = "controls" if kind == "log" else "pose_mean"

    def deflated(d, fx):
        p = d / "deflated.npz"
        np.savez_compressed(p, **arrays(fx))
        return cmd(d, fx, p)
    CASES.append(Case(cat, "deflated archive (np.savez_compressed)", deflated))

    def huge_shape(d, fx):
        a = {k: npy_bytes(v) for k, v in arrays(fx).items()}
        a[big] = huge_shape_member((2**31, 2))  # 32 GiB declared, 64 bytes present
        return cmd(d, fx, write_zip(d / "huge.npz", a))
    CASES.append(Case(cat, "array header declares 32 GiB", huge_shape, resource=True))

    def huge_string(d, fx):
        a = {k: npy_bytes(v) for k, v in arrays(fx).items()}
        a["header"] = huge_shape_member((), dtype="<U2000000000")
        return cmd(d, fx, write_zip(d / "hugestr.npz", a))
    CASES.append(Case(cat, "header dtype <U2000000000 (8 GB declared)", huge_string, resource=True))

    def neg_shape(d, fx):
        a = {k: npy_bytes(v) for k, v in arrays(fx).items()}
        a[big] = huge_shape_member((-1, 2))
        return cmd(d, fx, write_zip(d / "neg.npz", a))
    CASES.append(Case(cat, "negative shape in an array header", neg_shape))

    def object_dtype(d, fx):
        a = {k: npy_bytes(v) for k, v in arrays(fx).items()}
        a[big] = huge_shape_member((1,), dtype="|O", payload=b"\x80\x04N.")
        return cmd(d, fx, write_zip(d / "obj.npz", a))
    CASES.append(Case(cat, "object dtype (a pickle)", object_dtype))

    def bad_magic(d, fx):
        a = {k: npy_bytes(v) for k, v in arrays(fx).items()}
        a[big] = b"\x93NUMPY\x09\x00" + a[big][8:]
        return cmd(d, fx, write_zip(d / "magic.npz", a))
    CASES.append(Case(cat, "unknown .npy version 9.0", bad_magic))

    def bad_header_dict(d, fx):
        a = {k: npy_bytes(v) for k, v in arrays(fx).items()}
        raw = a[big]
        end = raw.index(b"\n") + 1
        bad = b"{'descr': 'xx', 'fortran_order': 3, 'shape': 'a'}".ljust(end - 11)
        a[big] = raw[:10] + bad + b"\n" + raw[end:]
        return cmd(d, fx, write_zip(d / "hdr.npz", a))
    CASES.append(Case(cat, "array header dict with wrong types", bad_header_dict))

    def short_data(d, fx):
        a = {k: npy_bytes(v) for k, v in arrays(fx).items()}
        a[big] = a[big][:-40]
        return cmd(d, fx, write_zip(d / "short.npz", a))
    CASES.append(Case(cat, "array data 40 bytes short", short_data))

    def duplicate(d, fx):
        p = d / "dup.npz"
        import warnings
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            with zipfile.ZipFile(p, "w") as zf:
                for k, v in arrays(fx).items():
                    zf.writestr(k + ".npy", npy_bytes(v))
                zf.writestr(big + ".npy", npy_bytes(np.zeros((3, 3))))
        return cmd(d, fx, p)
    CASES.append(Case(cat, "duplicate member", duplicate))

    def not_npy(d, fx):
        a = {k: npy_bytes(v) for k, v in arrays(fx).items()}
        p = write_zip(d / "extra.npz", a)
        with zipfile.ZipFile(p, "a") as zf:
            zf.writestr("readme.txt", b"hello")
        return cmd(d, fx, p)
    CASES.append(Case(cat, "a member that is not .npy", not_npy))

    def single_npy(d, fx):
        p = d / "single.npz"
        p.write_bytes(npy_bytes(np.zeros(3)))
        return cmd(d, fx, p)
    CASES.append(Case(cat, "a bare .npy", single_npy))

    def bomb(d, fx):
        a = arrays(fx)
        others = {k: v for k, v in a.items() if k != big}
        return cmd(d, fx, deflate_bomb(d / "bomb.npz", 3_000_000_000, name=big + ".npy", others=others))
    CASES.append(Case(cat, "deflate bomb (3 GB of zeros)", bomb, resource=True, slow=True))

    def directory(d, fx):
        p = d / "dir.npz"
        p.mkdir()
        return cmd(d, fx, p)
    CASES.append(Case(cat, "a directory", directory))

    def fifo(d, fx):
        p = d / "fifo.npz"
        os.mkfifo(p)
        return cmd(d, fx, p)
    CASES.append(Case(cat, "a FIFO", fifo, resource=True))


_member_cases("log")
_member_cases("estimate")


# --- JSON headers

def _deep(n=100_000):
    return "[" * n + "]" * n


def _json_header_cases():
    variants = {
        "nested 100 000 deep": lambda h: _deep(),
        "nested objects 50 000 deep": lambda h: '{"a":' * 50_000 + "1" + "}" * 50_000,
        "an integer of 5000 digits": lambda h: '{"schema": ' + "7" * 5000 + "}",
        "not JSON": lambda h: "{schema: log",
        "a JSON list": lambda h: "[1, 2]",
        "NaN version": lambda h: json.dumps({**h, "version": float("nan")}),
        "schema not a string": lambda h: json.dumps({**h, "schema": {"a": 1}}),
        "deep nesting inside a known key": lambda h: json.dumps(h)[:-1] + ', "extra": ' + _deep(50_000) + "}",
    }
    for kind in ("log", "estimate"):
        for name, fn in variants.items():
            def make(d, fx, kind=kind, fn=fn):
                if kind == "log":
                    p = write_arrays(d / "h.npz", with_header(fx.log_arrays, fn(fx.log_header())))
                    return _log_cmd(d, p)
                p = write_arrays(d / "h.npz", with_header(fx.est_arrays, fn(fx.est_header())))
                return _est_cmd(d, fx, p)
            CASES.append(Case(f"JSON header ({kind})", name, make))


_json_header_cases()


# --- 2. physical bounds of a log's header and arrays

def _log_bound_cases():
    def hdr(path, value):
        def edit(h):
            o = h
            for k in path[:-1]:
                o = o[k]
            o[path[-1]] = value
            return h
        return edit

    header_edits = {
        "assumed sigma_v 1e300": hdr(("assumed_noise", "sigma_v"), 1e300),
        "assumed sigma_r 1e300": hdr(("assumed_noise", "sigma_r"), 1e300),
        "assumed sigma_b 1e-320 (subnormal)": hdr(("assumed_noise", "sigma_b"), 1e-320),
        "true sigma_g 1e308": hdr(("true_noise", "sigma_g"), 1e308),
        "max_range 1e300": hdr(("sensor", "max_range"), 1e300),
        "dt 1e-300": hdr(("vehicle", "dt"), 1e-300),
        "dt 1e300": hdr(("vehicle", "dt"), 1e300),
        "wheelbase 1e300": hdr(("vehicle", "wheelbase"), 1e300),
        "observe_every 10**30": hdr(("sensor", "observe_every"), 10**30),
        "sigma true (a boolean)": hdr(("assumed_noise", "sigma_v"), True),
        "vehicle a list": hdr(("vehicle",), [1, 2]),
        "outlier_share 1 (every sighting gross)": hdr(("outlier_share",), 1.0),
        "outlier_share -0.1": hdr(("outlier_share",), -0.1),
        "outlier_share NaN": hdr(("outlier_share",), float("nan")),
        "outlier_share a string": hdr(("outlier_share",), "0.02"),
        "detection_probability 0": hdr(("detection_probability",), 0.0),
        "coalescence an unknown method": hdr(("coalescence",), "resample-move"),
        "coalescence a number": hdr(("coalescence",), 1),
    }
    for name, fn in header_edits.items():
        def make(d, fx, fn=fn):
            return _log_cmd(d, write_arrays(d / "b.npz", with_header(fx.log_arrays, fn(fx.log_header()))))
        CASES.append(Case("log bounds", name, make))

    def arr(name, fn):
        def make(d, fx):
            a = dict(fx.log_arrays)
            a[name] = fn(a[name].copy())
            return _log_cmd(d, write_arrays(d / "b.npz", a))
        return make

    def setv(idx, value):
        def fn(x):
            x[idx] = value
            return x
        return fn

    array_edits = {
        "control 1e308": ("controls", setv((3, 0), 1e308)),
        "true control -1e300": ("true_controls", setv((5, 1), -1e300)),
        "true pose x 1e300": ("true_poses", setv((7, 0), 1e300)),
        "landmark at 1e308": ("landmarks", setv((1, 1), 1e308)),
        "heading 1e10": ("true_poses", setv((4, 2), 1e10)),
        "bearing 100 rad": ("obs_bearing", setv(2, 100.0)),
        "range -1": ("obs_range", setv(0, -1.0)),
        "landmark id 2^63 (uint64)": ("landmark_ids", lambda x: np.array([*x[:-1].tolist(), 2**63], np.uint64)),
        "landmark ids uint64 max": ("landmark_ids", lambda x: np.full(x.shape, 2**64 - 1, np.uint64)
                                    - np.arange(len(x), dtype=np.uint64)),
        "obs_step uint64 2^64-1": ("obs_step", lambda x: np.array([*x[:-1].tolist(), 2**64 - 1], np.uint64)),
        "controls as strings": ("controls", lambda x: x.astype("U8")),
        "controls complex": ("controls", lambda x: x.astype(complex)),
        "controls 3-D": ("controls", lambda x: x[:, :, None]),
        "true_poses empty": ("true_poses", lambda x: x[:0]),
    }
    for name, (aname, fn) in array_edits.items():
        CASES.append(Case("log bounds", name, arr(aname, fn)))


_log_bound_cases()


def _estimate_bound_cases():
    def arr(name, fn):
        def make(d, fx):
            a = dict(fx.est_arrays)
            a[name] = fn(a[name].copy())
            return _est_cmd(d, fx, write_arrays(d / "e.npz", a))
        return make

    edits = {
        "landmark id 2^63 (uint64)": ("landmark_ids", lambda x: (np.arange(len(x)) + 2**63).astype(np.uint64)
                                      if len(x) else np.array([2**63], np.uint64)),
        "epochs uint64 near 2^64": ("epochs", lambda x: (x.astype(np.uint64) + np.uint64(2**64 - 2**40))),
        "epochs beyond the log": ("epochs", lambda x: x + 10**9),
        "heading 100 rad": ("pose_mean", lambda x: (x.__setitem__((2, 2), 100.0), x)[1]),
        "epochs float": ("epochs", lambda x: x.astype(float)),
        "pose_cov wrong shape": ("pose_cov", lambda x: x[:, :2]),
        "ess 2-D": ("ess", lambda x: x[:, None]),
    }
    for name, (aname, fn) in edits.items():
        CASES.append(Case("estimate bounds", name, arr(aname, fn)))

    def hdr_edit(fn):
        def make(d, fx):
            return _est_cmd(d, fx, write_arrays(d / "e.npz", with_header(fx.est_arrays, fn(fx.est_header()))))
        return make
    hedits = {
        "log_sha256 of another log": lambda h: {**h, "log_sha256": "0" * 64},
        "n_resamples -1": lambda h: {**h, "n_resamples": -1},
        "wall_time_s a list": lambda h: {**h, "wall_time_s": [1]},
        "config a string": lambda h: {**h, "config": "x"},
    }
    for name, fn in hedits.items():
        CASES.append(Case("estimate bounds", name, hdr_edit(fn)))


_estimate_bound_cases()


# --- course files

def _course_cases():
    base = tiny_course_dict()
    variants = {
        "nested 100 000 deep": _deep(),
        "landmarks nested deep": json.dumps(base)[:-1] + ', "x": ' + _deep(60_000) + "}",
        "string landmark ids": json.dumps({**base, "landmark_ids": ["a", "b", "c", "d", "e", "f"]}),
        "float landmark ids": json.dumps({**base, "landmark_ids": [10.5, 11.2, 12.0, 13.0, 14.0, 15.0]}),
        "boolean landmark ids": json.dumps({**base, "landmark_ids": [True, False, 12, 13, 14, 15]}),
        "landmark id 2^63": json.dumps({**base, "landmark_ids": [2**63, 11, 12, 13, 14, 15]}),
        "landmark id 10^30": json.dumps({**base, "landmark_ids": [10**30, 11, 12, 13, 14, 15]}),
        "waypoint at 1e308": json.dumps({**base, "waypoints": [[1e308, 0.0], [20.0, 15.0]]}),
        "landmark at -1e300": json.dumps({**base, "landmarks": [[-1e300, 0.0]] + base["landmarks"][1:]}),
        "waypoint Infinity": json.dumps({**base, "waypoints": [[float("inf"), 0.0]]}),
        "an integer of 5000 digits": '{"landmarks": [[' + "9" * 5000 + ', 0]], "waypoints": [[1, 1]]}',
        "name an object": json.dumps({**base, "name": {"a": [1]}}),
        "ids a string": json.dumps({**base, "landmark_ids": "abc"}),
        "ids ragged": json.dumps({**base, "landmark_ids": [[1], 2, 3, 4, 5, 6]}),
        "landmarks ragged": json.dumps({**base, "landmarks": [[1, 2], [3]]}),
        "not UTF-8": b"\xff\xfe{\x00",
        "a JSON string": '"course"',
    }
    for name, text in variants.items():
        def make(d, fx, text=text):
            p = d / "c.json"
            (p.write_bytes if isinstance(text, bytes) else p.write_text)(text)
            return ["simulate", "--course", str(p), "-o", str(d / "out.npz")]
        CASES.append(Case("course file", name, make))

    def mat(d, fx):
        p = d / "c.mat"
        p.write_bytes(b"MATLAB 5.0 MAT-file" + bytes(200))
        return ["simulate", "--course", str(p), "-o", str(d / "out.npz")]
    CASES.append(Case("course file", "corrupt .mat", mat))


_course_cases()


# --- command-line options

def _option_cases():
    def sim(*extra):
        def make(d, fx):
            return ["simulate", "--course", str(fx.course), *extra, "-o", str(d / "out.npz")]
        return make

    def run(*extra, est="fastslam1"):
        def make(d, fx):
            shutil.copy(fx.log, d / "log.npz")
            return ["run", est, str(d / "log.npz"), *extra, "-o", str(d / "out.npz")]
        return make

    def mr(*extra):
        def make(d, fx):
            return ["mrclam", str(fx.mrclam), "--robot", "1", *extra, "-o", str(d / "out.npz")]
        return make

    def metrics(*extra):
        def make(d, fx):
            shutil.copy(fx.log, d / "log.npz")
            shutil.copy(fx.est, d / "est.npz")
            return ["metrics", str(d / "log.npz"), str(d / "est.npz"), *extra]
        return make

    opts = {
        ("simulate", "negative --seed"): sim("--seed", "-1"),
        ("simulate", "--seed 2^64"): sim("--seed", str(2**64)),
        ("simulate", "--seed 10^400"): sim("--seed", "1" + "0" * 400),
        ("simulate", "--inflation 1e300"): sim("--inflation", "1e300"),
        ("simulate", "--inflation nan"): sim("--inflation", "nan"),
        ("simulate", "--inflation 1e-320"): sim("--inflation", "1e-320"),
        ("simulate", "--loops 0"): sim("--loops", "0"),
        ("simulate", "--loops 1000000000"): sim("--loops", "1000000000"),
        ("simulate", "unknown regime"): sim("--regime", "nope"),
        ("run", "negative --seed"): run("--seed", "-5"),
        ("run", "--particles 1000000000"): run("--particles", "1000000000"),
        ("run", "--set n_particles=1000000000"): run("--set", "n_particles=1000000000"),
        ("run", "--particles 0"): run("--particles", "0"),
        ("run", "--resample-threshold 1e300"): run("--resample-threshold", "1e300"),
        ("run", "--set n_particles=-3"): run("--set", "n_particles=-3"),
        ("run", "--set n_particles=1e300"): run("--set", "n_particles=1e300"),
        ("run", "--set garbage=1"): run("--set", "garbage=1"),
        ("mrclam", "--dt 1e-7"): mr("--dt", "1e-7"),
        ("mrclam", "--dt 1e-6 (too many steps)"): mr("--dt", "1e-6"),
        ("mrclam", "--dt inf"): mr("--dt", "inf"),
        ("mrclam", "--inflation 1e300"): mr("--inflation", "1e300"),
        ("mrclam", "--sigma-r 1e300"): mr("--sigma-r", "1e300"),
        ("mrclam", "--sigma-v -1"): mr("--sigma-v", "-1"),
        ("mrclam", "--robot 9"): mr("--robot", "9"),
        ("mrclam", "--start 1e300"): mr("--start", "1e300"),
        ("mrclam", "--duration nan"): mr("--duration", "nan"),
        ("mrclam", "--observe-every 0"): mr("--observe-every", "0"),
        ("metrics", "--divergence-threshold nan"): metrics("--divergence-threshold", "nan"),
        ("metrics", "--divergence-threshold -1"): metrics("--divergence-threshold", "-1"),
    }
    for (verb, name), make in opts.items():
        CASES.append(Case(f"options ({verb})", name, make,
                          resource=("1000000000" in name or "1e-7" in name or "1e-6" in name)))

    def report_seed(d, fx):
        (d / "sweep").mkdir()
        return ["report", str(d / "sweep"), "--seed", "-1", "-o", str(d / "rep")]
    CASES.append(Case("options (report)", "negative --seed", report_seed))

    def sweep_workers(d, fx):
        return ["sweep", "--profile", "smoke", "--workers", "0", "-o", str(d / "sw")]
    CASES.append(Case("options (sweep)", "--workers 0", sweep_workers, resource=True))

    def sweep_workers_neg(d, fx):
        return ["sweep", "--profile", "smoke", "--workers", "-4", "-o", str(d / "sw")]
    CASES.append(Case("options (sweep)", "--workers -4", sweep_workers_neg, resource=True))


_option_cases()


# --- 6. MRCLAM plausibility

def _mrclam_cases():
    def edit(fname, fn):
        def make(d, fx):
            dd = d / "MRCLAM_Tiny"
            shutil.copytree(fx.mrclam, dd)
            p = dd / fname
            lines = p.read_text().splitlines()
            lines = fn(lines)
            p.write_text("\n".join(lines) + "\n")
            return ["mrclam", str(dd), "--robot", "1", "-o", str(d / "out.npz")]
        return make

    def col(i, j, value):
        def fn(lines):
            parts = lines[i].split()
            parts[j] = value
            lines[i] = " ".join(parts)
            return lines
        return fn

    def append(row):
        def fn(lines):
            return [*lines, row]
        return fn

    variants = {
        "ground-truth heading 1e10": ("Robot1_Groundtruth.dat", col(50, 3, "1e10")),
        "ground-truth x 1e300": ("Robot1_Groundtruth.dat", col(50, 1, "1e300")),
        "range 1e300": ("Robot1_Measurement.dat", col(20, 2, "1e300")),
        "range 5000 m": ("Robot1_Measurement.dat", col(20, 2, "5000")),
        "bearing 100 rad": ("Robot1_Measurement.dat", col(20, 3, "100")),
        "negative barcode (measurement)": ("Robot1_Measurement.dat", col(20, 1, "-7")),
        "negative barcode (Barcodes.dat)": ("Barcodes.dat", col(3, 1, "-81")),
        "negative subject (landmarks)": ("Landmark_Groundtruth.dat", col(2, 0, "-8")),
        "landmark at 1e300": ("Landmark_Groundtruth.dat", col(2, 1, "1e300")),
        "odometry v 1e308": ("Robot1_Odometry.dat", col(100, 1, "1e308")),
        "odometry omega -1e300": ("Robot1_Odometry.dat", col(100, 2, "-1e300")),
        "odometry record at +1e7 s": ("Robot1_Odometry.dat", append(f"{MRCLAM_T0 + 1e7:.3f} 0.05 0.0")),
        "ground truth at +1e7 s": ("Robot1_Groundtruth.dat", append(f"{MRCLAM_T0 + 1e7:.3f} 1.0 0.0 0.0")),
        "negative time": ("Robot1_Odometry.dat", col(1, 0, "-5")),
        "barcode 1e30": ("Robot1_Measurement.dat", col(20, 1, "1e30")),
    }
    for name, (fname, fn) in variants.items():
        CASES.append(Case("MRCLAM plausibility", name, edit(fname, fn), resource="1e7" in name))


_mrclam_cases()


# --- 3. clobbering

def _clobber_cases():
    cat = "output clobbering"

    def run_onto(target):
        def make(d, fx):
            log = d / "log.npz"
            shutil.copy(fx.log, log)
            if target == "self":
                out = log
            elif target == "symlink to input":
                out = d / "link.npz"
                out.symlink_to(log)
            elif target == "hard link to input":
                out = d / "hard.npz"
                os.link(log, out)
            return ["run", "deadreckoning", str(log), "-o", str(out)]
        return make

    for t in ("self", "symlink to input", "hard link to input"):
        CASES.append(Case(cat, f"run -o {t}", run_onto(t)))

    def sim_onto(kind):
        def make(d, fx):
            out = d / "out.npz"
            if kind == "text file":
                out.write_text("precious notes\n")
            elif kind == "symlink":
                (d / "target.txt").write_text("precious\n")
                out.symlink_to(d / "target.txt")
            elif kind == "dangling symlink":
                out.symlink_to(d / "nowhere.txt")
            elif kind == "FIFO":
                os.mkfifo(out)
            elif kind == "directory":
                out.mkdir()
                (out / "keep.txt").write_text("x")
            elif kind == "the course file":
                out = d / "course.json"
                shutil.copy(fx.course, out)
                return ["simulate", "--course", str(out), "-o", str(out)]
            elif kind == "a foreign .npz":
                np.savez(out, a=np.zeros(3))
            elif kind == "/dev/null":
                out = Path("/dev/null")
            return ["simulate", "--course", str(fx.course), "-o", str(out)]
        return make

    for k in ("text file", "symlink", "dangling symlink", "FIFO", "directory", "the course file",
              "a foreign .npz", "/dev/null"):
        CASES.append(Case(cat, f"simulate -o {k}", sim_onto(k), destructive_before=(k == "/dev/null"),
                          resource=(k == "FIFO")))

    def mrclam_onto(d, fx):
        dd = d / "MRCLAM_Tiny"
        shutil.copytree(fx.mrclam, dd)
        return ["mrclam", str(dd), "--robot", "1", "-o", str(dd / "Robot1_Odometry.dat")]
    CASES.append(Case(cat, "mrclam -o DIR/Robot1_Odometry.dat", mrclam_onto))

    def export_onto(d, fx):
        shutil.copy(fx.log, d / "log.npz")
        shutil.copy(fx.est, d / "est.npz")
        (d / "x").mkdir()
        (d / "x" / "true.tum").write_text("my own trajectory\n")
        return ["export", str(d / "log.npz"), str(d / "est.npz"), "-o", str(d / "x")]
    CASES.append(Case(cat, "export over a foreign true.tum", export_onto))

    def export_input(d, fx):
        shutil.copy(fx.log, d / "true.tum")
        shutil.copy(fx.est, d / "est.npz")
        return ["export", str(d / "true.tum"), str(d / "est.npz"), "-o", str(d)]
    CASES.append(Case(cat, "export over its own input", export_input))

    def export_file(d, fx):
        shutil.copy(fx.log, d / "log.npz")
        shutil.copy(fx.est, d / "est.npz")
        (d / "x").write_text("a file, not a directory\n")
        return ["export", str(d / "log.npz"), str(d / "est.npz"), "-o", str(d / "x")]
    CASES.append(Case(cat, "export -o a regular file", export_file))


_clobber_cases()


# --- sweep files (up-front limits), sweep directories (collect), gate references

def _sweep_file_cases():
    def variant(fn):
        def make(d, fx):
            p = d / "s.toml"
            p.write_text(fn(SWEEP_TOML.format(course=fx.course)))
            return ["sweep", str(p), "--workers", "1", "--no-progress", "-o", str(d / "sw")]
        return make

    variants = {
        "seeds = 1000000000": lambda t: t.replace("seeds = 2", "seeds = 1000000000"),
        "seeds = 9000 x 30 configurations (270 000 tasks)": lambda t: t.replace("seeds = 2", "seeds = 9000") +
            '\n[[estimators]]\nname = "fastslam1"\nn_particles = [' + ", ".join(str(i) for i in range(10, 39)) + "]\n",
        "loops = 1000000000": lambda t: t.replace("seeds = 2", "seeds = 2\nloops = 1000000000"),
        "inflation = 1e300": lambda t: t.replace('name = "nominal"', 'name = "nominal"\ninflation = 1e300'),
        "motion_scale = 1e300": lambda t: t.replace("motion_scale = 2.0", "motion_scale = 1e300"),
        "sensor_scale = 1e-300": lambda t: t.replace("motion_scale = 2.0", "motion_scale = 2.0\nsensor_scale = 1e-300"),
        "n_particles = 1000000000": lambda t: t + '\n[[estimators]]\nname = "fastslam1"\nn_particles = 1000000000\n',
        "root_seed = -1": lambda t: t.replace("seeds = 2", "seeds = 2\nroot_seed = -1"),
        "not TOML": lambda t: t + "\n[[[",
        "seeds a string": lambda t: t.replace("seeds = 2", 'seeds = "many"'),
    }
    for name, fn in variants.items():
        CASES.append(Case("sweep file", name, variant(fn), resource="1000000000" in name or "9000" in name))


_sweep_file_cases()


def _sweep_dir_cases():
    def variant(fn, verb="collect"):
        def make(d, fx):
            sw = d / "sw"
            shutil.copytree(fx.sweep, sw)
            fn(sw)
            return ["collect", str(sw)]
        return make

    def result(sw) -> Path:
        return sorted((sw / "results").glob("*.json"))[0]

    def edit_doc(fn):
        def apply(sw):
            p = result(sw)
            doc = json.loads(p.read_text())
            fn(doc)
            p.write_text(json.dumps(doc))
        return apply

    def redigest(fn):
        """An edit that also fixes the digest (a hand-made file that is well-formed JSON)."""
        def apply(sw):
            p = result(sw)
            doc = json.loads(p.read_text())
            fn(doc)
            try:
                from validation.rundir.store import result_digest
            except ImportError:  # the code before issue 14 had no digests
                pass
            else:
                doc["digest"] = result_digest(doc)
            p.write_text(json.dumps(doc))
        return apply

    def first_series(doc):
        return next(iter(doc["series"].values()))

    variants = {
        "a result value edited": edit_doc(lambda d: d["row"].__setitem__("ate_raw", 0.001)),
        "a result truncated": lambda sw: result(sw).write_text(result(sw).read_text()[:200]),
        "an empty result file": lambda sw: result(sw).write_text(""),
        "a result nested 100 000 deep": lambda sw: result(sw).write_text(_deep()),
        "bad base64 (digest fixed)": redigest(lambda d: first_series(d).__setitem__("b64", "@@@not base64@@@")),
        "bad shape (digest fixed)": redigest(lambda d: first_series(d).__setitem__("shape", [10**6, 10**6])),
        "object dtype in a series (digest fixed)": redigest(lambda d: first_series(d).__setitem__("dtype", "|O")),
        "trial a string (digest fixed)": redigest(lambda d: d["row"].__setitem__("trial", "first")),
        "row without task_id (digest fixed)": redigest(lambda d: d["row"].pop("task_id")),
        "row a list (digest fixed)": redigest(lambda d: d.__setitem__("row", [1, 2])),
        "status unknown (digest fixed)": redigest(lambda d: d["row"].__setitem__("status", "great")),
        "series of unequal lengths (digest fixed)": redigest(
            lambda d: d["series"].__setitem__("epoch", {"dtype": "<i8", "shape": [1], "b64": "AAAAAAAAAAA="})),
        "manifest a list": lambda sw: (sw / "manifest.json").write_text("[1, 2, 3]"),
        "manifest nested 100 000 deep": lambda sw: (sw / "manifest.json").write_text(_deep()),
        "manifest without sweep_hash": lambda sw: (sw / "manifest.json").write_text(
            json.dumps({k: v for k, v in json.loads((sw / "manifest.json").read_text()).items() if k != "sweep_hash"})),
    }
    for name, fn in variants.items():
        CASES.append(Case("sweep directory (collect)", name, variant(fn)))


_sweep_dir_cases()


def _gate_cases():
    def variant(fn):
        def make(d, fx):
            sw = d / "sw"
            shutil.copytree(fx.sweep, sw)
            ref = d / "ref.json"
            with contextlib.redirect_stdout(io.StringIO()):
                from validation.cli import main

                assert main(["gate", str(sw), "--reference", str(ref), "--update"]) == 0
            doc = json.loads(ref.read_text())
            fn(doc)
            ref.write_text(json.dumps(doc))
            return ["gate", str(sw), "--reference", str(ref)]
        return make

    def set_first(key, value):
        def fn(doc):
            doc["entries"][0][key] = value
        return fn

    variants = {
        "entries []": lambda doc: doc.__setitem__("entries", []),
        "ci [null, null]": lambda doc: doc["entries"][0]["ate"].__setitem__("ci", [None, None]),
        "median null": lambda doc: doc["entries"][0]["ate"].__setitem__("median", None),
        "divergence k > n": set_first("divergence", {"k": 5, "n": 2, "rate": 2.5, "ci": [0, 1]}),
        "divergence n = 0": set_first("divergence", {"k": 0, "n": 0, "rate": 0, "ci": [0, 1]}),
        "an entry without metrics": lambda doc: doc["entries"].__setitem__(0, {"regime": "nominal",
                                                                              "label": "deadreckoning"}),
        "an entry a string": lambda doc: doc["entries"].__setitem__(0, "nominal"),
        "entries an object": lambda doc: doc.__setitem__("entries", {"a": 1}),
        "ate a number": set_first("ate", 3.0),
    }
    for name, fn in variants.items():
        CASES.append(Case("gate reference", name, variant(fn)))

    def update_empty(d, fx):
        sw = d / "sw"
        shutil.copytree(fx.sweep, sw)
        for p in (sw / "results").glob("*.json"):
            p.unlink()
        with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
            from validation.cli import main

            main(["collect", str(sw)])
        return ["gate", str(sw), "--reference", str(d / "ref.json"), "--update"]
    CASES.append(Case("gate reference", "--update from a sweep with no results", update_empty))


_gate_cases()


# --- round 4 (issue 26): every writer through the output guard, histories as input, tables as caches


def _main_quiet(argv) -> int:
    from validation.cli import main

    with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
        return main([str(a) for a in argv])


def _sweep_copy(d: Path, fx: Fixtures) -> Path:
    sw = d / "sw"
    shutil.copytree(fx.sweep, sw)
    return sw


def _history_copy(d: Path, fx: Fixtures, sql: str | None = None) -> Path:
    """A copy of the fixtures' history (the fixture sweep added once), edited by ``sql``."""
    db = d / "h.duckdb"
    shutil.copy(fx.history, db)
    shutil.copy(str(fx.history) + ".lock", str(db) + ".lock")
    if sql:
        import duckdb

        con = duckdb.connect(str(db))
        con.execute(sql)
        con.close()
    return db


def _output_guard_cases():
    cat = "output guard (issue 26 cases 1-4)"

    def report_over(kind):
        def make(d, fx):
            sw = _sweep_copy(d, fx)
            rep = d / "rep"
            rep.mkdir()
            if kind == "symlink":  # case 1: the figure would be written through the link
                (d / "thesis.txt").write_text("my thesis\n")
                (rep / "divergence.png").symlink_to("../thesis.txt")
            elif kind == "foreign png":
                (rep / "distributions.png").write_bytes(b"\x89PNG\r\n\x1a\nsomebody else's figure")
            elif kind == "foreign csv":
                (rep / "per_seed.csv").write_text("my,own,table\n")
            elif kind == "forged record":  # a record that is not the guard's (wrong digest)
                (rep / "per_seed.csv").write_text("my,own,table\n")
                (rep / ".fastslam-bench-outputs.json").write_text(json.dumps(
                    {"schema": "fastslam-bench.outputs/1", "files": {"per_seed.csv": ["0" * 64]}}))
            elif kind == "FIFO":
                os.mkfifo(rep / "index.html")
            return ["report", str(sw), "-o", str(rep)]
        return make

    for k in ("symlink", "foreign png", "foreign csv", "forged record", "FIFO"):
        CASES.append(Case(cat, f"report -o DIR over a {k}", report_over(k), resource=(k == "FIFO")))

    def export_over(fmt, name, text):
        def make(d, fx):
            shutil.copy(fx.log, d / "log.npz")
            shutil.copy(fx.est, d / "est.npz")
            (d / "x").mkdir()
            (d / "x" / name).write_text(text)
            return ["export", str(d / "log.npz"), str(d / "est.npz"), "-o", str(d / "x"), "--format", fmt]
        return make

    CASES.append(Case(cat, "export over another tool's estimate.tum with the TUM header (case 2)",
                      export_over("tum", "estimate.tum", "# timestamp tx ty tz qx qy qz qw\n1 0 0 0 0 0 0 1\n")))
    CASES.append(Case(cat, "export --format kitti over a foreign times.txt",
                      export_over("kitti", "times.txt", "0.0\n0.1\n")))

    def trends_over(kind):
        def make(d, fx):
            db = _history_copy(d, fx)
            out = d / "tr"
            out.mkdir()
            if kind == "foreign index.html":
                (out / "index.html").write_text("<html>my page</html>\n")
            elif kind == "foreign trends.md":
                (out / "trends.md").write_text("# my notes\n")
            elif kind == "symlinked index.html":
                (d / "page.html").write_text("<html>mine</html>\n")
                (out / "index.html").symlink_to("../page.html")
            return ["history", "report", "--db", str(db), "-o", str(out)]
        return make

    for k in ("foreign index.html", "foreign trends.md", "symlinked index.html"):
        CASES.append(Case(cat, f"history report -o DIR over a {k} (case 3)", trends_over(k)))

    def gate_update_over(d, fx):
        sw = _sweep_copy(d, fx)
        (d / "notes.md").write_text("# my notes\n")
        return ["gate", str(sw), "--reference", str(d / "notes.md"), "--update"]
    CASES.append(Case(cat, "gate --reference notes.md --update (case 4)", gate_update_over))

    def gate_update_link(d, fx):
        sw = _sweep_copy(d, fx)
        (d / "real.json").write_text("{}\n")
        (d / "ref.json").symlink_to("real.json")
        return ["gate", str(sw), "--reference", str(d / "ref.json"), "--update"]
    CASES.append(Case(cat, "gate --update onto a symlinked reference", gate_update_link))


_output_guard_cases()


def _history_db_cases():
    """Case 5 (something else as --db), the tracebacks of damaged histories, case 14 (a FIFO)."""
    cat = "history database (cases 5, 14, tracebacks)"

    def other_file(kind):
        def make(d, fx, verb):
            if kind == "a CSV":
                db = d / "x.csv"
                db.write_text("a,b\n1,2\n")
            elif kind == "a JSON file":
                db = d / "x.json"
                db.write_text('{"a": 1}\n')
            elif kind == "a Parquet file":
                db = d / "x.parquet"
                shutil.copy(fx.sweep / "runs.parquet", db)
            elif kind == "an SQLite file":
                import sqlite3

                db = d / "x.sqlite"
                con = sqlite3.connect(db)
                con.execute("CREATE TABLE t (x)")
                con.commit()
                con.close()
            elif kind == "an empty file":
                db = d / "x.duckdb"
                db.write_bytes(b"")
            elif kind == "a FIFO":
                db = d / "x.duckdb"
                os.mkfifo(db)
            elif kind == "a directory":
                db = d / "x.duckdb"
                db.mkdir()
            elif kind == "a FIFO as the lock file":
                db = _history_copy(d, fx)
                os.unlink(str(db) + ".lock")
                os.mkfifo(str(db) + ".lock")
            return db
        return make

    def damaged(kind):
        sql = {"with no tables": "DROP TABLE entries; DROP TABLE sweeps; CREATE TABLE other (x INTEGER)",
               "a renamed column": "ALTER TABLE entries RENAME COLUMN vals TO values_",
               "a dropped column": "ALTER TABLE sweeps DROP COLUMN n_failed",
               "entries a view": "CREATE TABLE e2 AS SELECT * FROM entries; DROP TABLE entries; "
                                 "CREATE VIEW entries AS SELECT * FROM e2",
               "vals stored as text": "CREATE TABLE e2 AS SELECT * REPLACE (CAST(vals AS VARCHAR) AS vals) FROM "
                                      "entries; DROP TABLE entries; ALTER TABLE e2 RENAME TO entries"}.get(kind)

        def make(d, fx, verb):
            db = _history_copy(d, fx, sql)
            if kind == "cut in half":
                data = db.read_bytes()
                db.write_bytes(data[: len(data) // 2])
            return db
        return make

    kinds = {k: other_file(k) for k in ("a CSV", "a JSON file", "a Parquet file", "an SQLite file", "an empty file",
                                        "a FIFO", "a directory", "a FIFO as the lock file")}
    kinds.update({k: damaged(k) for k in ("cut in half", "with no tables", "a renamed column", "a dropped column",
                                          "entries a view", "vals stored as text")})

    def wrap(fn, verb):
        def make(d, fx):
            db = fn(d, fx, verb)
            if verb == "add":
                return ["history", "add", str(_sweep_copy(d, fx)), "--db", str(db)]
            if verb == "report":
                return ["history", "report", "--db", str(db), "-o", str(d / "tr")]
            return ["gate", str(_sweep_copy(d, fx)), "--db", str(db)]
        return make

    for name, fn in kinds.items():
        for verb in ("add", "report", "gate"):
            CASES.append(Case(cat, f"history {verb} --db {name}", wrap(fn, verb), resource="FIFO" in name))


_history_db_cases()


def _history_sweep_cases():
    """Case 6: failed sweeps are never added nor gated against; a history of empty entries compares nothing."""
    cat = "history sweeps (case 6)"

    def all_failed(d, fx):
        sw = _sweep_copy(d, fx)
        try:
            from validation.rundir.store import result_digest
        except ImportError:  # the tree before round 4 (run as a script for the before table)
            from validation.sweep.store import result_digest

        for p in (sw / "results").glob("*.json"):
            doc = json.loads(p.read_text())
            doc["row"].update(status="failed", error="RuntimeError: diverged")
            doc["digest"] = result_digest(doc)
            p.write_text(json.dumps(doc))
        for t in ("runs.parquet", "series.parquet", "tables.json"):
            (sw / t).unlink(missing_ok=True)
        _main_quiet(["collect", sw])
        db = _history_copy(d, fx)
        return ["history", "add", str(sw), "--db", str(db)]
    CASES.append(Case(cat, "history add of a sweep whose runs all failed", all_failed))

    rename = "UPDATE sweeps SET sweep_id = 'other'; UPDATE entries SET sweep_id = 'other';"

    def gate_against(sql):
        def make(d, fx):
            db = _history_copy(d, fx, rename + sql)
            return ["gate", str(_sweep_copy(d, fx)), "--db", str(db)]
        return make

    CASES.append(Case(cat, "gate --db against a history whose only sweep failed",
                      gate_against("UPDATE sweeps SET n_failed = n_runs")))
    CASES.append(Case(cat, "gate --db against a history of empty and NaN entries",
                      gate_against("UPDATE entries SET median = 'nan', lo = NULL, hi = NULL, vals = [], "
                                   "n = 0, k = 0")))


_history_sweep_cases()


TRAJECTORY_TEXT: dict = {}  # the builders of valid trajectory files (for the tests' positive controls)


def _trajectory_cases():
    """Cases 8, 13, 14 (--tum), the non-UTF-8 files and the infinite options: trajectory files of other tools."""
    cat = "trajectory files (cases 8, 13, 14)"
    global TRAJECTORY_TEXT

    def truth(fx):
        h = fx.log_header()
        dt = h["vehicle"]["dt"]
        poses = fx.log_arrays["true_poses"]
        return np.arange(len(poses)) * dt, poses

    def tum_text(t, poses, q=None):
        half = 0.5 * poses[:, 2]
        rows = []
        for k in range(len(t)):
            qq = q if q is not None else (0.0, 0.0, math.sin(half[k]), math.cos(half[k]))
            vals = (t[k], poses[k, 0], poses[k, 1], 0.0, *qq)
            rows.append(" ".join(repr(float(v)) for v in vals) + "\n")
        return "# timestamp tx ty tz qx qy qz qw\n" + "".join(rows)

    def kitti_text(poses, mat=None):
        rows = []
        for x, y, h in poses:
            c, s = math.cos(h), math.sin(h)
            m = mat if mat is not None else (c, -s, 0, x, s, c, 0, y, 0, 0, 1, 0)
            rows.append(" ".join(repr(float(v)) for v in m) + "\n")
        return "".join(rows)

    TRAJECTORY_TEXT = {"truth": truth, "tum": tum_text, "kitti": kitti_text}

    def tum_case(fn):
        def make(d, fx):
            shutil.copy(fx.log, d / "log.npz")
            p = d / "other.tum"
            data = fn(fx, *truth(fx))
            (p.write_bytes if isinstance(data, bytes) else p.write_text)(data)
            return ["metrics", str(d / "log.npz"), "--tum", str(p)]
        return make

    def kitti_case(fn, times=None):
        def make(d, fx):
            shutil.copy(fx.log, d / "log.npz")
            t, poses = truth(fx)
            p = d / "poses.txt"
            data = fn(fx, t, poses)
            (p.write_bytes if isinstance(data, bytes) else p.write_text)(data)
            argv = ["metrics", str(d / "log.npz"), "--kitti", str(p)]
            if times is not None:
                tp = d / "times.txt"
                tdata = times(t)
                (tp.write_bytes if isinstance(tdata, bytes) else tp.write_text)(tdata)
                argv += ["--times", str(tp)]
            return argv
        return make

    def x_at(value):
        def fn(fx, t, poses):
            text = tum_text(t, poses).splitlines(keepends=True)
            parts = text[5].split()
            parts[1] = value
            text[5] = " ".join(parts) + "\n"
            return "".join(text)
        return fn

    tum = {
        "all timestamps equal (case 8)": lambda fx, t, p: tum_text(np.zeros_like(t), p),
        "timestamps reversed": lambda fx, t, p: tum_text(t[::-1], p),
        "all-zero quaternions (case 8)": lambda fx, t, p: tum_text(t, p, q=(0.0, 0.0, 0.0, 0.0)),
        "quaternion of norm 2": lambda fx, t, p: tum_text(t, p, q=(0.0, 0.0, 0.0, 2.0)),
        "x = 1e308 (case 8)": x_at("1e308"),
        "x = 2e7 (beyond the coordinate bound)": x_at("2e7"),
        "x = 1_0 (case 8)": x_at("1_0"),
        "x in Arabic-Indic digits": x_at("\u0663"),
        "not UTF-8": lambda fx, t, p: b"\xff\xfe" + tum_text(t, p).encode("utf-16-le"),
        "200 000 shuffled lines (case 13)": lambda fx, t, p: "".join(
            np.random.default_rng(0).permutation(
                tum_text(np.arange(200_000) * 0.01, np.resize(p, (200_000, 3))).splitlines(keepends=True)[1:])),
    }
    for name, fn in tum.items():
        CASES.append(Case(cat, f"--tum {name}", tum_case(fn), resource="200 000" in name))

    def big_sparse(d, fx):  # 10 million lines' worth: refused by its size before it is read
        shutil.copy(fx.log, d / "log.npz")
        p = d / "huge.tum"
        with open(p, "wb") as f:
            f.truncate(600 << 20)
        return ["metrics", str(d / "log.npz"), "--tum", str(p)]
    CASES.append(Case(cat, "--tum a 600 MB file (case 13)", big_sparse, resource=True))

    def many_rows(d, fx):
        shutil.copy(fx.log, d / "log.npz")
        shutil.copy(fx.log, d / "log.npz")
        t, poses = truth(fx)
        (d / "poses.txt").write_text(kitti_text(poses))
        (d / "times.txt").write_text("".join(f"{i}\n" for i in range(1_000_001)))
        return ["metrics", str(d / "log.npz"), "--kitti", str(d / "poses.txt"), "--times", str(d / "times.txt")]
    CASES.append(Case(cat, "--times with 1 000 001 rows (case 13)", many_rows, resource=True))

    def special(kind):
        def make(d, fx):
            shutil.copy(fx.log, d / "log.npz")
            p = d / "other.tum"
            if kind == "FIFO":
                os.mkfifo(p)
            else:
                p.mkdir()
            return ["metrics", str(d / "log.npz"), "--tum", str(p)]
        return make
    CASES.append(Case(cat, "--tum a FIFO (case 14)", special("FIFO"), resource=True))
    CASES.append(Case(cat, "--tum a directory", special("dir")))

    kitti = {
        "a matrix that is not a rotation (case 8)": kitti_case(
            lambda fx, t, p: kitti_text(p, mat=(2, 0, 0, 1, 0, 2, 0, 1, 0, 0, 2, 0))),
        "a reflection": kitti_case(lambda fx, t, p: kitti_text(p, mat=(1, 0, 0, 1, 0, -1, 0, 1, 0, 0, 1, 0))),
        "not UTF-8": kitti_case(lambda fx, t, p: kitti_text(p).encode() + b"\xc3\x28\n"),
        "--times reversed (case 8)": kitti_case(lambda fx, t, p: kitti_text(p),
                                               times=lambda t: "".join(f"{float(v)!r}\n" for v in t[::-1])),
        "--times all equal": kitti_case(lambda fx, t, p: kitti_text(p), times=lambda t: "0.5\n" * len(t)),
        "--times not UTF-8": kitti_case(lambda fx, t, p: kitti_text(p), times=lambda t: b"\x80\x81\n" * len(t)),
    }
    for name, make in kitti.items():
        CASES.append(Case(cat, f"--kitti {name}", make))

    def opt(*extra):
        def make(d, fx):
            shutil.copy(fx.log, d / "log.npz")
            t, poses = truth(fx)
            (d / "x.tum").write_text(tum_text(t, poses))
            return ["metrics", str(d / "log.npz"), "--tum", str(d / "x.tum"), *extra]
        return make
    CASES.append(Case(cat, "--max-diff inf", opt("--max-diff", "inf")))
    CASES.append(Case(cat, "--rpe-delta inf --rpe-unit m", opt("--rpe-delta", "inf", "--rpe-unit", "m")))


_trajectory_cases()


def _reader_cases():
    """Case 14 beyond --db and --tum: a FIFO as --course and in courses = [...]; a TOML nested deep."""
    cat = "bounded readers (case 14, tracebacks)"

    def course_fifo(d, fx):
        p = d / "c.json"
        os.mkfifo(p)
        return ["simulate", "--course", str(p), "-o", str(d / "out.npz")]
    CASES.append(Case(cat, "simulate --course a FIFO", course_fifo, resource=True))

    def courses_fifo(d, fx):
        p = d / "c.json"
        os.mkfifo(p)
        t = SWEEP_TOML.format(course=fx.course).replace(f'course = "{fx.course}"', f'courses = ["{p}"]')
        (d / "s.toml").write_text(t)
        return ["sweep", str(d / "s.toml"), "--workers", "1", "--no-progress", "-o", str(d / "sw")]
    CASES.append(Case(cat, "sweep courses = [a FIFO]", courses_fifo, resource=True))

    def toml_fifo(d, fx):
        os.mkfifo(d / "s.toml")
        return ["sweep", str(d / "s.toml"), "--workers", "1", "--no-progress", "-o", str(d / "sw")]
    CASES.append(Case(cat, "sweep FILE a FIFO", toml_fifo, resource=True))

    def toml_deep(d, fx):
        (d / "s.toml").write_text(SWEEP_TOML.format(course=fx.course) + "x = " + "[" * 100_000 + "]" * 100_000 + "\n")
        return ["sweep", str(d / "s.toml"), "--workers", "1", "--no-progress", "-o", str(d / "sw")]
    CASES.append(Case(cat, "a sweep TOML nested 100 000 deep", toml_deep))

    def toml_utf(d, fx):
        (d / "s.toml").write_bytes(SWEEP_TOML.format(course=fx.course).encode() + b"# \xff\n")
        return ["sweep", str(d / "s.toml"), "--workers", "1", "--no-progress", "-o", str(d / "sw")]
    CASES.append(Case(cat, "a sweep TOML not UTF-8", toml_utf))

    def sweep_lock_fifo(d, fx):
        (d / "sw").mkdir()
        os.mkfifo(d / "sw" / ".lock")
        return ["sweep", str(fx.sweep_toml), "--workers", "1", "--no-progress", "-o", str(d / "sw")]
    CASES.append(Case(cat, "sweep -o DIR whose .lock is a FIFO", sweep_lock_fifo, resource=True))


_reader_cases()


def _size_cap_cases():
    """Cases 9 and 16: sizes and names checked before any work."""
    cat = "sizes and names up front (cases 9, 16)"

    def sweep_file(edit, *extra):
        def make(d, fx):
            (d / "s.toml").write_text(edit(SWEEP_TOML.format(course=fx.course)))
            return ["sweep", str(d / "s.toml"), "--workers", "1", "--no-progress", "-o", str(d / "sw"), *extra]
        return make

    same = lambda t: t  # noqa: E731
    variants = {
        "isam2 extra_updates = 1000000000": (lambda t: t.replace('name = "deadreckoning"',
                                                                 'name = "isam2"\nextra_updates = 1000000000'), ()),
        "clutter = 1e9": (lambda t: t.replace("motion_scale = 2.0", "motion_scale = 2.0\nclutter = 1e9"), ()),
        "--until-decided --max-seeds 1000000000000": (same, ("--until-decided", "--max-seeds", "1000000000000")),
        "--until-decided --max-seeds 20000": (same, ("--until-decided", "--max-seeds", "20000")),
        "--until-decided --claims nope (case 9)": (same, ("--until-decided", "--claims", "nope")),
    }
    for name, (edit, extra) in variants.items():
        CASES.append(Case(cat, name, sweep_file(edit, *extra), resource=True))

    def sim_clutter(d, fx):
        return ["simulate", "--course", str(fx.course), "--clutter", "1e9", "-o", str(d / "out.npz")]
    CASES.append(Case(cat, "simulate --clutter 1e9", sim_clutter, resource=True))


_size_cap_cases()


def _victoria_and_start_cases():
    """Case 10 (Victoria Park bounds), Victoria ids above int64, and tasks that cannot start refused up front."""
    cat = "Victoria Park and tasks that cannot start (case 10)"

    def victoria_file():
        from datasets.victoria import default_path

        return default_path()

    def edit(tag, field, value, which=0):
        def make(d, fx):
            lines = victoria_file().read_text().splitlines()
            idx = [i for i, ln in enumerate(lines) if ln.startswith(tag)][which]
            parts = lines[idx].split()
            parts[field] = value
            lines[idx] = " ".join(parts)
            (d / "v.txt").write_text("\n".join(lines) + "\n")
            return ["victoria", "--file", str(d / "v.txt"), "-o", str(d / "out.npz")]
        return make

    variants = {
        "odometry covariance 1e300": edit("ODOMETRY", 6, "1e300", which=5),
        "odometry dtheta 1e6 rad": edit("ODOMETRY", 5, "1e6", which=5),
        "odometry dx 1e300": edit("ODOMETRY", 3, "1e300", which=5),
        "landmark covariance 1e300": edit("LANDMARK", 5, "1e300", which=3),
        "landmark at 1e300 m": edit("LANDMARK", 3, "1e300", which=3),
        "landmark id above int64": edit("LANDMARK", 2, str(2**64), which=3),
        "pose id above int64": edit("ODOMETRY", 2, str(2**70), which=0),
    }
    for name, make in variants.items():
        CASES.append(Case(cat, name, make))

    def window_past_end(d, fx):
        (d / "v.toml").write_text('name = "v"\nseeds = 1\nkeep_estimates = "none"\n[source]\nkind = "victoria"\n'
                                  'start = 6000\nduration = 5000\n[[estimators]]\nname = "deadreckoning"\n')
        return ["sweep", str(d / "v.toml"), "--workers", "1", "--no-progress", "-o", str(d / "sw")]
    CASES.append(Case(cat, "a Victoria sweep whose window runs past the end of the file", window_past_end))

    def inert_observation_noise(verb):
        def make(d, fx):
            if verb == "victoria":
                return ["victoria", "-o", str(d / "out.npz"), "--observation-noise", "propagated"]
            (d / "v.toml").write_text('name = "v"\nseeds = 1\nkeep_estimates = "none"\n[source]\nkind = "victoria"\n'
                                      'observation_noise = "propagated"\n[[estimators]]\nname = "deadreckoning"\n')
            return ["sweep", str(d / "v.toml"), "--workers", "1", "--no-progress", "-o", str(d / "sw")]
        return make
    for verb in ("victoria", "sweep"):
        CASES.append(Case(cat, f"{verb}: an observation noise the default noise would ignore",
                          inert_observation_noise(verb)))

    def still_course(verb):
        def make(d, fx):
            c = tiny_course_dict()
            c["waypoints"] = [[0.0, 0.0]]
            (d / "c.json").write_text(json.dumps(c))
            if verb == "simulate":
                return ["simulate", "--course", str(d / "c.json"), "-o", str(d / "out.npz")]
            (d / "s.toml").write_text(SWEEP_TOML.format(course=d / "c.json"))
            return ["sweep", str(d / "s.toml"), "--workers", "1", "--no-progress", "-o", str(d / "sw")]
        return make
    for verb in ("simulate", "sweep"):
        CASES.append(Case(cat, f"{verb}: a course whose only waypoint is the start", still_course(verb)))


_victoria_and_start_cases()


# ------------------------------------------------------------------------------------- judging


def snapshot(root: Path) -> dict:
    """Every entry under ``root``: kind, mode, inode, size, and a digest of regular files' bytes."""
    out = {}
    for dirpath, dirnames, filenames in os.walk(root, followlinks=False):
        for name in dirnames + filenames:
            p = Path(dirpath) / name
            st = os.lstat(p)
            if stat.S_ISREG(st.st_mode):
                digest = hashlib.sha256(p.read_bytes()).hexdigest()
            elif stat.S_ISLNK(st.st_mode):
                digest = os.readlink(p)
            else:
                digest = None
            out[str(p.relative_to(root))] = (stat.S_IFMT(st.st_mode), st.st_ino, st.st_size, digest)
    return out


def _device_state(argv):
    if "/dev/null" in argv:
        st = os.lstat("/dev/null")
        return (stat.S_IFMT(st.st_mode), st.st_rdev)
    return None


@dataclass
class Outcome:
    status: object
    stderr: str
    traceback: bool
    changed: list

    def verdict(self) -> str:
        if self.traceback:
            return "traceback"
        if self.status == "timeout":
            return "timeout"
        if self.status == "memory":
            return "out of memory"
        if self.status != 2:
            return f"exit {self.status}"
        if self.changed:
            return "files changed"
        lines = [ln for ln in self.stderr.splitlines() if ln.strip()]
        if len(lines) != 1:
            return f"{len(lines)} stderr lines"
        return "ok"


def run_inprocess(argv) -> tuple[object, str, bool]:
    from validation.cli import main

    err, out = io.StringIO(), io.StringIO()
    tb = False
    try:
        with contextlib.redirect_stderr(err), contextlib.redirect_stdout(out):
            status = main(argv)
    except SystemExit as e:
        status = e.code
    except MemoryError:
        status = "memory"
        tb = True
        err.write(traceback.format_exc())
    except BaseException:
        status = "exception"
        tb = True
        err.write(traceback.format_exc())
    return status, err.getvalue(), tb or "Traceback (most recent call last)" in err.getvalue()


def _vm_size() -> int:
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith("VmSize:"):
                return int(line.split()[1]) * 1024
    return 0


def run_limited(argv, memory=MEMORY_LIMIT, timeout=TIMEOUT_S) -> tuple[object, str, bool]:
    """Run the command line in a forked child (the imports are already done, so this is fast) whose
    address space may grow by at most ``memory`` bytes (RLIMIT_AS), killed after ``timeout`` s."""
    import select
    import signal
    import time

    r, w = os.pipe()
    pid = os.fork()
    if pid == 0:  # child
        try:
            os.close(r)
            limit = _vm_size() + memory
            _resource.setrlimit(_resource.RLIMIT_AS, (limit, limit))
            status, err, tb = run_inprocess(argv)
            payload = [status if isinstance(status, int) else str(status), err[-20000:], tb]
        except BaseException as e:  # noqa: BLE001 - anything is reported to the parent
            payload = ["memory" if isinstance(e, MemoryError) else "exception", repr(e), True]
        try:
            data = json.dumps(payload).encode()
            while data:
                data = data[os.write(w, data):]
        finally:
            os._exit(0)
    os.close(w)
    chunks, deadline, timed_out = [], time.monotonic() + timeout, False
    with os.fdopen(r, "rb", buffering=0) as f:
        while True:
            left = deadline - time.monotonic()
            ready = select.select([f], [], [], max(0.0, left))[0] if left > 0 else []
            if not ready:
                timed_out = True
                os.kill(pid, signal.SIGKILL)
                break
            chunk = f.read(65536)
            if not chunk:
                break
            chunks.append(chunk)
    _, wstatus = os.waitpid(pid, 0)
    if timed_out:
        return "timeout", "", False
    try:
        status, err, tb = json.loads(b"".join(chunks).decode())
    except ValueError:
        return f"child died ({wstatus})", "", True
    return status, err, tb


def run_case(c: Case, fx: Fixtures, workdir: Path, *, limited: bool | None = None) -> Outcome:
    d = Path(tempfile.mkdtemp(prefix="case-", dir=workdir))
    argv = c.make(d, fx)
    before = snapshot(d)
    dev = _device_state(argv)
    use_sub = c.resource if limited is None else limited
    status, err, tb = run_limited(argv) if use_sub else run_inprocess(argv)
    after = snapshot(d)
    changed = sorted(k for k in set(before) | set(after) if before.get(k) != after.get(k))
    if dev is not None and _device_state(argv) != dev:
        changed.append("/dev/null")
    shutil.rmtree(d, ignore_errors=True)
    return Outcome(status, err, tb, changed)


def table(results: dict) -> str:
    """Markdown table: category, cases, ok, and the failure kinds."""
    by_cat = defaultdict(Counter)
    for c, verdict in results.items():
        by_cat[c.category][verdict] += 1
    lines = ["| category | cases | ok | not ok (kinds) |", "|---|---:|---:|---|"]
    tot = Counter()
    for cat, cnt in by_cat.items():
        n = sum(cnt.values())
        bad = ", ".join(f"{k} {v}" for k, v in sorted(cnt.items()) if k != "ok")
        lines.append(f"| {cat} | {n} | {cnt['ok']} | {bad} |")
        tot.update(cnt)
    bad = ", ".join(f"{k} {v}" for k, v in sorted(tot.items()) if k != "ok")
    lines.append(f"| **all** | {sum(tot.values())} | {tot['ok']} | {bad} |")
    return "\n".join(lines)


def main(argv=None) -> int:
    import argparse

    ap = argparse.ArgumentParser()
    ap.add_argument("--no-resource", action="store_true")
    ap.add_argument("--skip-destructive", action="store_true")
    ap.add_argument("--verbose", "-v", action="store_true")
    ap.add_argument("--category", action="append", help="only these categories (substring match)")
    args = ap.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        fx = Fixtures(Path(tmp) / "fixtures")
        results = {}
        for c in CASES:
            if args.category and not any(k in c.category for k in args.category):
                continue
            if args.skip_destructive and c.destructive_before:
                results[c] = "not run (destructive)"
                continue
            if args.no_resource and c.resource:
                results[c] = "not run (resource)"
                continue
            o = run_case(c, fx, Path(tmp))
            results[c] = o.verdict()
            if args.verbose:
                last = (o.stderr.strip().splitlines() or [""])[-1][:160]
                print(f"{results[c]:>14}  {c.id}  | {last}", file=sys.stderr)
    print(table(results))
    return 0


if __name__ == "__main__":
    _resource.setrlimit(_resource.RLIMIT_CORE, (0, 0))
    sys.exit(main())
