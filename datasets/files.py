"""Files of the suite: atomic writing (a temporary name in the same directory, then ``os.replace``)
and the guarded reading of ``.npz`` archives with a JSON header (logs, estimates)."""

from __future__ import annotations

import contextlib
import errno
import json
import os
import stat
import struct
import tempfile
import zipfile
import zlib
from pathlib import Path

import numpy as np

from .errors import BenchError, ConfigError


def _default_mode() -> int:
    """0o666 minus the process umask: the mode an ordinary ``open(path, "w")`` would give."""
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith("Umask:"):
                    return 0o666 & ~int(line.split()[1], 8)
    except OSError:
        pass
    return 0o644


@contextlib.contextmanager
def atomic_path(path, suffix=""):
    """Yield a temporary path beside ``path``; on success it is renamed onto ``path``.

    On any exception the temporary file is removed and ``path`` is left as it was, so a reader never
    sees a half-written file.
    """
    path = Path(path)
    if path.is_dir():  # fail before making a temporary file (the error then names the target)
        raise IsADirectoryError(errno.EISDIR, "is a directory", str(path))
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=suffix + ".tmp", dir=path.parent)
    os.close(fd)
    try:
        yield Path(tmp)
        with open(tmp, "rb+") as f:
            os.fsync(f.fileno())
        os.chmod(tmp, _default_mode())  # mkstemp makes 0600; give the file the usual permissions
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


def write_npz_atomic(path, arrays: dict) -> None:
    """Write ``arrays`` as an uncompressed ``.npz`` at ``path`` atomically."""
    with atomic_path(path) as tmp, open(tmp, "wb") as f:
        np.savez(f, **arrays)


def write_text_atomic(path, text: str) -> None:
    with atomic_path(path) as tmp:
        Path(tmp).write_text(text)


def write_bytes_atomic(path, data: bytes) -> None:
    with atomic_path(path) as tmp:
        Path(tmp).write_bytes(data)


#: Exceptions a corrupted archive can raise inside zipfile and numpy (a bad central directory:
#: "zip file version", "compression method is not supported", "strong encryption"; a bad member).
_ARCHIVE_ERRORS = (zipfile.BadZipFile, zipfile.LargeZipFile, EOFError, OSError, ValueError, KeyError, TypeError,
                   IndexError, OverflowError, NotImplementedError, RuntimeError, struct.error, zlib.error,
                   RecursionError, MemoryError)


def _local_header(zf: zipfile.ZipFile, info):
    """(compression method, flags) of a member's local file header, or None if there is none."""
    zf.fp.seek(info.header_offset)
    raw = zf.fp.read(30)
    if len(raw) != 30 or raw[:4] != b"PK\x03\x04":
        return None
    flags, method = struct.unpack("<HH", raw[6:10])
    return method, flags


def _npz_members(zf: zipfile.ZipFile, size: int, path, error_cls) -> list:
    """The members of an archive, checked before any is read: ``.npy`` names, no duplicates, not
    encrypted, stored (the format is uncompressed: a deflated member is refused before inflating),
    sizes consistent with the archive's own size."""
    infos = zf.infolist()
    seen = set()
    for info in infos:
        name = info.filename
        field = name[:-4] if name.endswith(".npy") else name
        if not name.endswith(".npy"):
            raise error_cls("archive member is not a .npy array", path=path, field=name)
        if field in seen:
            raise error_cls("duplicate archive member", path=path, field=field)
        seen.add(field)
        if info.flag_bits & 0x1:
            raise error_cls("encrypted archive member", path=path, field=field)
        if info.compress_type != zipfile.ZIP_STORED:
            raise error_cls(f"compressed archive member (zip method {info.compress_type}); the format is an "
                            "uncompressed .npz", path=path, field=field)
        local = _local_header(zf, info)
        if local is None or local[0] != info.compress_type or local[1] & 0x1:
            raise error_cls("archive member's local header is missing or disagrees with the central directory",
                            path=path, field=field)
        if info.file_size != info.compress_size or info.file_size > size:
            raise error_cls(f"archive member claims {info.file_size} bytes ({info.compress_size} stored) in a "
                            f"file of {size} bytes", path=path, field=field)
    return infos


def _read_member(zf: zipfile.ZipFile, info, path, error_cls, field) -> np.ndarray:
    """One ``.npy`` member: its header is read first and the array's declared size compared with the
    member's size before anything is allocated."""
    with zf.open(info) as f:
        version = np.lib.format.read_magic(f)
        if version == (1, 0):
            shape, _, dtype = np.lib.format.read_array_header_1_0(f)
        elif version in ((2, 0), (3, 0)):
            shape, _, dtype = np.lib.format.read_array_header_2_0(f)
        else:
            raise ValueError(f"unknown .npy format version {version}")
        header_len = f.tell()
    if dtype.hasobject:
        raise error_cls("object array (pickled data is never read)", path=path, field=field)
    n = 1
    for d in shape:
        n *= int(d)
    declared = n * dtype.itemsize
    if declared > info.file_size - header_len:
        raise error_cls(f"array header declares shape {shape} of {dtype} ({declared} bytes) but the member holds "
                        f"{info.file_size - header_len} bytes", path=path, field=field)
    with zf.open(info) as f:
        return np.lib.format.read_array(f, allow_pickle=False)


def read_npz(path, error_cls):
    """Every array of the ``.npz`` at ``path`` (no pickles); ``error_cls`` names the file and array.

    A hostile archive is refused with ``error_cls`` before it costs memory: compressed, encrypted or
    duplicate members, sizes beyond the file's, an array header declaring more bytes than its member
    holds, and any error of a corrupted zip directory."""
    path = Path(path)
    if not path.exists():
        raise error_cls("no such file", path=path)
    if not path.is_file():
        raise error_cls("not a regular file", path=path)
    size = path.stat().st_size
    try:
        with open(path, "rb") as f:
            magic = f.read(6)
    except OSError as e:
        raise error_cls(f"cannot read ({e.strerror or e})", path=path) from None
    if magic == b"\x93NUMPY":
        raise error_cls("not a .npz archive (a single .npy array)", path=path)
    out = {}
    field = None
    try:
        with zipfile.ZipFile(path) as zf:
            for info in _npz_members(zf, size, path, error_cls):
                field = info.filename[:-4]
                out[field] = _read_member(zf, info, path, error_cls, field)
    except BenchError:
        raise
    except _ARCHIVE_ERRORS as e:
        what = "not a readable .npz file" if field is None else "unreadable array"
        raise error_cls(f"{what} ({type(e).__name__}: {e})"[:300], path=path, field=field) from None
    return out


def parse_json(text: str):
    """``json.loads`` whose every failure is a ValueError with a short message: bad JSON, nesting
    too deep for the parser (RecursionError), an integer beyond Python's digit limit."""
    try:
        return json.loads(text)
    except json.JSONDecodeError as e:
        raise ValueError(f"not valid JSON ({e.msg} at line {e.lineno} column {e.colno})") from None
    except RecursionError:
        raise ValueError("not valid JSON (nested too deeply)") from None
    except ValueError as e:
        raise ValueError(f"not valid JSON ({str(e)[:120]})") from None


def parse_json_header(arr, path, error_cls):
    if arr.ndim != 0 or arr.dtype.kind not in "US":
        raise error_cls(f"must be a 0-d string array holding JSON, got dtype {arr.dtype} shape {arr.shape}",
                        path=path, field="header")
    try:
        return parse_json(str(arr[()]))
    except ValueError as e:
        raise error_cls(str(e), path=path, field="header") from None


# -------------------------------------------------------------------------------- output files

#: The first line of a TUM trajectory this suite writes (validation.export).
TUM_HEADER = "# timestamp tx ty tz qx qy qz qw"
#: The first bytes of the report pages this suite writes (validation.report: summary.md, index.html).
REPORT_HEADERS = ("# fastslam-bench report:",
                  "<!DOCTYPE html><html><head><meta charset='utf-8'><title>fastslam-bench report:")
SCHEMA_PREFIX = "fastslam-bench."


def is_suite_file(path) -> bool:
    """Whether ``path`` is a file this suite wrote, judged by its schema: a ``.npz`` whose header is
    a JSON object with ``schema`` "fastslam-bench.*" (a log, an estimate), a JSON file with such a
    ``schema``, a TUM trajectory starting with :data:`TUM_HEADER` or a report page starting with one
    of :data:`REPORT_HEADERS`. Never raises."""
    path = Path(path)
    try:
        with open(path, "rb") as f:
            head = f.read(64)
        if head.startswith(b"PK"):
            with zipfile.ZipFile(path) as zf:
                info = zf.getinfo("header.npy")
                if info.compress_type != zipfile.ZIP_STORED or info.file_size > 1 << 24:
                    return False
                arr = _read_member(zf, info, path, ValueError, "header")
            schema = parse_json(str(arr[()])).get("schema")
        elif head.startswith(TUM_HEADER.encode()) or any(head.startswith(h.encode()[:64]) for h in REPORT_HEADERS):
            return True
        else:
            if path.stat().st_size > 1 << 26:
                return False
            schema = parse_json(path.read_text()).get("schema")
        return isinstance(schema, str) and schema.startswith(SCHEMA_PREFIX)
    except Exception:  # anything unreadable is not ours
        return False


def check_output(path, *, inputs=(), force=False, field="--output", ours=is_suite_file) -> Path:
    """Refuse to write ``path`` unless that is safe; raise ConfigError naming ``field``.

    * an output that is one of ``inputs`` (the same file, also through a symlink or a hard link) is
      refused, even with ``force``;
    * anything there that is not a regular file (a symlink, a FIFO, a device such as ``/dev/null``,
      a directory, a socket) is refused, even with ``force``: the writer would replace it;
    * an existing regular file is replaced only if ``ours(path)`` says this suite wrote it (its
      schema), or with ``force``.
    """
    path = Path(path)
    for src in inputs:
        try:
            same = path.exists() and Path(src).exists() and os.path.samefile(path, src)
        except OSError:
            same = False
        if same:
            raise ConfigError(f"{path} is an input of this command ({src}); refusing to overwrite it", field=field)
    try:
        st = os.lstat(path)
    except FileNotFoundError:
        return path
    except OSError as e:
        raise ConfigError(f"{path}: {e.strerror or e}", field=field) from None
    mode = st.st_mode
    if stat.S_ISLNK(mode):
        raise ConfigError(f"{path} is a symbolic link; refusing to replace it (write to its target or another "
                          "name)", field=field)
    if not stat.S_ISREG(mode):
        kind = ("a directory" if stat.S_ISDIR(mode) else "a FIFO" if stat.S_ISFIFO(mode) else
                "a device" if stat.S_ISCHR(mode) or stat.S_ISBLK(mode) else "a socket" if stat.S_ISSOCK(mode)
                else "not a regular file")
        raise ConfigError(f"{path} is {kind}; refusing to replace it", field=field)
    if not force and not ours(path):
        raise ConfigError(f"{path} exists and is not a file this suite wrote; refusing to overwrite it (give "
                          "--force to replace it)", field=field)
    return path


def check_output_dir(path, *, field="--output") -> Path:
    """A directory to write into: refused if something other than a directory (or a symlink to one)
    is there."""
    path = Path(path)
    if os.path.lexists(path) and not path.is_dir():
        raise ConfigError(f"{path} exists and is not a directory", field=field)
    return path
