"""Files of the suite: atomic writing (a temporary name in the same directory, then ``os.replace``)
and the guarded reading of ``.npz`` archives with a JSON header (logs, estimates)."""

from __future__ import annotations

import contextlib
import errno
import hashlib
import json
import os
import re
import shutil
import stat
import struct
import tempfile
import tokenize
import zipfile
import zlib
from pathlib import Path

import numpy as np

from .errors import BenchError, ConfigError

#: errno values that are faults of the environment (a full disk, a quota, a read-only or failing file
#: system), never of the input or of an estimator: not stored as a result, the command stops.
ENVIRONMENT_ERRNOS = frozenset({errno.ENOSPC, errno.EDQUOT, errno.EROFS, errno.EIO})


def is_environment_fault(exc: BaseException) -> bool:
    """Whether ``exc`` (or an exception it was raised from) is an OSError of :data:`ENVIRONMENT_ERRNOS`."""
    seen = 0
    while exc is not None and seen < 20:
        if isinstance(exc, OSError) and exc.errno in ENVIRONMENT_ERRNOS:
            return True
        exc = exc.__cause__ or exc.__context__
        seen += 1
    return False


class EnvironmentFault(BenchError):
    """A command stopped by a fault of its environment (a full disk): one line, exit 2; nothing of
    it is stored as a result, so the same command resumes once the fault is gone."""


def environment_fault(exc: BaseException, doing: str) -> EnvironmentFault:
    """The one line for ``exc`` (see :func:`is_environment_fault`) met while ``doing``."""
    e = exc
    while e is not None and not (isinstance(e, OSError) and e.errno in ENVIRONMENT_ERRNOS):
        e = e.__cause__ or e.__context__
    e = e or exc
    code = errno.errorcode.get(getattr(e, "errno", None) or 0, "?")
    where = f" ({e.filename})" if getattr(e, "filename", None) else ""
    return EnvironmentFault(f"stopped {doing}: {getattr(e, 'strerror', None) or e} [{code}]{where}; nothing of the "
                            "interrupted work was stored: fix it and run the same command again to resume")


#: How a stored failure row names an environment fault (``OSError: [Errno 28] ...``): not a result.
_FAULT_ERRNOS = "|".join(str(n) for n in sorted(ENVIRONMENT_ERRNOS))
_FAULT_TEXT = re.compile(rf"\[Errno ({_FAULT_ERRNOS})\]")


def is_fault_text(text) -> bool:
    """Whether an error text stored by an older version was an environment fault (recomputed on resume)."""
    return isinstance(text, str) and _FAULT_TEXT.search(text) is not None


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
    with contextlib.suppress(FileNotFoundError):
        mode = os.lstat(path).st_mode
        if not stat.S_ISREG(mode):  # the rename would replace a link, a FIFO or a device
            raise ConfigError(f"{path} is {_kind(mode)}; refusing to replace it", field=path.name)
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
                   RecursionError, MemoryError, SyntaxError, tokenize.TokenError)  # numpy's header parser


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


# --------------------------------------------------------------------------------- input files


def read_input_bytes(path, *, limit: int, error_cls, field=None, what: str = "file") -> bytes:
    """The bytes of the input file ``path``, bounded: a regular file only (a symlink is followed; a
    FIFO, device, socket or directory is refused without being opened for reading, so nothing
    blocks), its size checked against ``limit`` before it is read, and read with ``O_NONBLOCK`` and
    at most ``limit + 1`` bytes (a file that grows meanwhile is refused too). ``error_cls`` names the
    file (and ``field``)."""
    path = Path(path)
    try:
        st = os.stat(path)
    except FileNotFoundError:
        raise error_cls("no such file", path=path, field=field) from None
    except OSError as e:
        raise error_cls(f"cannot read ({e.strerror or e})", path=path, field=field) from None
    if not stat.S_ISREG(st.st_mode):
        raise error_cls(f"is {_kind(st.st_mode)}, not a regular {what}", path=path, field=field)
    if st.st_size > limit:
        raise error_cls(f"is {st.st_size} bytes, above the limit of {limit} bytes for a {what}", path=path,
                        field=field)
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK)
    except OSError as e:
        raise error_cls(f"cannot read ({e.strerror or e})", path=path, field=field) from None
    try:
        if not stat.S_ISREG(os.fstat(fd).st_mode):  # replaced between the stat and the open
            raise error_cls(f"is not a regular {what}", path=path, field=field)
        chunks, n = [], 0
        while n <= limit:
            chunk = os.read(fd, min(1 << 20, limit + 1 - n))
            if not chunk:
                break
            chunks.append(chunk)
            n += len(chunk)
    except OSError as e:
        if is_environment_fault(e):
            raise
        raise error_cls(f"cannot read ({e.strerror or e})", path=path, field=field) from None
    finally:
        os.close(fd)
    if n > limit:
        raise error_cls(f"is above the limit of {limit} bytes for a {what}", path=path, field=field)
    return b"".join(chunks)


def read_input_text(path, *, limit: int, error_cls, field=None, what: str = "file") -> str:
    """:func:`read_input_bytes` decoded as UTF-8; a file that is not UTF-8 is refused with the offset
    of its first bad byte."""
    data = read_input_bytes(path, limit=limit, error_cls=error_cls, field=field, what=what)
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as e:
        raise error_cls(f"not a UTF-8 text file (byte 0x{data[e.start]:02x} at offset {e.start})", path=path,
                        field=field) from None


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
#
# One output guard for every writer of the suite (logs, estimates, reports, exports, references, history
# pages, sweep-directory files): nothing but a regular file is ever replaced (no symlink, FIFO, device,
# socket or directory), and an existing regular file only when this suite's own record says it wrote
# it: the sha256 of its bytes in the per-directory record :data:`RECORD_NAME`, written by the guard
# when it commits an output. A header or schema is no proof (anyone can write one). ``--force``
# replaces a foreign regular file, never an input, a link or a device.
#
# Writers stage their files in a temporary directory beside the target (:func:`guarded_outputs`,
# :func:`guarded_file`); only when every file was written are they checked again and moved into place,
# so a refusal or a fault (a full disk) leaves the target directory as it was, and a rerun works.

#: The per-directory record of the files this suite wrote there: {"schema": ..., "files": {name: [sha256, ...]}}.
RECORD_NAME = ".fastslam-bench-outputs.json"
RECORD_SCHEMA = "fastslam-bench.outputs/1"
_RECORD_LIMIT = 8 << 20
SCHEMA_PREFIX = "fastslam-bench."


def file_sha256(path) -> str:
    """sha256 of a file's bytes, read in 1 MiB blocks."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def _kind(mode) -> str:
    return ("a symbolic link" if stat.S_ISLNK(mode) else "a directory" if stat.S_ISDIR(mode) else
            "a FIFO" if stat.S_ISFIFO(mode) else "a device" if stat.S_ISCHR(mode) or stat.S_ISBLK(mode)
            else "a socket" if stat.S_ISSOCK(mode) else "not a regular file")


def read_record(directory) -> dict:
    """{name: [sha256, ...]} of the files the guard wrote into ``directory`` (empty when there is no
    record or it is not one: then nothing there counts as this suite's). Never raises."""
    p = Path(directory) / RECORD_NAME
    try:
        st = os.lstat(p)
        if not stat.S_ISREG(st.st_mode) or st.st_size > _RECORD_LIMIT:
            return {}
        doc = parse_json(p.read_text(encoding="utf-8"))
        files = doc.get("files") if isinstance(doc, dict) and doc.get("schema") == RECORD_SCHEMA else None
        if not isinstance(files, dict):
            return {}
        return {k: [d for d in v if isinstance(d, str)] for k, v in files.items()
                if isinstance(k, str) and isinstance(v, list)}
    except (OSError, ValueError, UnicodeError):
        return {}


def recorded(path, record: dict | None = None) -> bool:
    """Whether the file at ``path`` is one this suite wrote and nobody changed since: its sha256 is in
    the record of its directory. Never raises."""
    path = Path(path)
    rec = read_record(path.parent) if record is None else record
    digests = rec.get(path.name)
    if not digests:
        return False
    try:
        return file_sha256(path) in digests
    except OSError:
        return False


def is_suite_file(path) -> bool:
    """Whether ``path`` is a file this suite wrote (see :func:`recorded`)."""
    return recorded(path)


def check_output(path, *, inputs=(), force=False, field="--output", ours=None) -> Path:
    """Refuse to write ``path`` unless that is safe; raise ConfigError naming ``field``.

    * an output that is one of ``inputs`` (the same file, also through a symlink or a hard link) is
      refused, even with ``force``;
    * anything there that is not a regular file (a symlink, a FIFO, a device such as ``/dev/null``,
      a directory, a socket) is refused, even with ``force``: the writer would replace it;
    * an existing regular file is replaced only if this suite's record says it wrote it
      (:func:`recorded`; ``ours(path)`` may add another proof, e.g. a sweep manifest's entry), or
      with ``force``.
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
        raise ConfigError(f"{path} is {_kind(mode)}; refusing to replace it", field=field)
    if not force and not recorded(path) and not (ours is not None and ours(path)):
        raise ConfigError(f"{path} exists and is not a file this suite wrote (no matching digest in "
                          f"{RECORD_NAME}); refusing to overwrite it (give --force to replace it)", field=field)
    return path


def check_output_dir(path, *, field="--output") -> Path:
    """A directory to write into: refused if something other than a directory (or a symlink to one)
    is there, or if its record of written files is not a regular file."""
    path = Path(path)
    if os.path.lexists(path) and not path.is_dir():
        raise ConfigError(f"{path} exists and is not a directory", field=field)
    rec = path / RECORD_NAME
    if os.path.lexists(rec) and not stat.S_ISREG(os.lstat(rec).st_mode):
        raise ConfigError(f"{rec} is {_kind(os.lstat(rec).st_mode)}; refusing to write there", field=field)
    return path


def _write_record(directory: Path, files: dict) -> None:
    text = json.dumps({"schema": RECORD_SCHEMA, "files": files}, indent=1, sort_keys=True) + "\n"
    with atomic_path(directory / RECORD_NAME) as tmp:
        Path(tmp).write_text(text, encoding="utf-8")


def commit_outputs(staging, root, *, inputs=(), force=False, field="--output", ours=None) -> list[Path]:
    """Move every file of the directory ``staging`` into ``root``: each name is first checked by
    :func:`check_output` (all of them before any is moved), then the record of ``root`` is updated
    (the new digest, and the replaced file's while the move is under way), then the files are moved
    (``os.replace``, the same file system). Returns the paths written."""
    staging, root = Path(staging), Path(root)
    names = sorted(os.listdir(staging))
    for name in names:
        if not stat.S_ISREG(os.lstat(staging / name).st_mode):
            raise ConfigError(f"{staging / name}: the writer left something other than a file", field=field)
    targets = [check_output(root / name, inputs=inputs, force=force, field=field, ours=ours) for name in names]
    record = read_record(root)
    for name, target in zip(names, targets, strict=True):
        new = [file_sha256(staging / name)]
        if recorded(target, record):
            new.append(file_sha256(target))
        record[name] = list(dict.fromkeys(new))
    _write_record(root, record)
    for name, target in zip(names, targets, strict=True):
        os.replace(staging / name, target)
    return targets


@contextlib.contextmanager
def guarded_outputs(root, *, names=(), inputs=(), force=False, field="--output", ours=None):
    """Yield a staging directory inside ``root`` to write files into; when the block ends without an
    exception they are committed to ``root`` by :func:`commit_outputs`. ``names`` (the files the
    writer will make, when known) are checked before the block runs, so that a refusal costs no work.
    On any exception the staging directory is removed and ``root`` is left as it was."""
    root = check_output_dir(root, field=field)
    for name in names:
        check_output(root / name, inputs=inputs, force=force, field=field, ours=ours)
    made = [p for p in (root, *root.parents) if not os.path.lexists(p)]  # directories this call makes
    root.mkdir(parents=True, exist_ok=True)
    staging = Path(tempfile.mkdtemp(prefix=".fastslam-bench-staging.", dir=root))
    try:
        yield staging
        commit_outputs(staging, root, inputs=inputs, force=force, field=field, ours=ours)
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)
        for p in made:  # a refusal or a fault leaves no new empty directory behind
            with contextlib.suppress(OSError):
                p.rmdir()
        raise
    finally:
        shutil.rmtree(staging, ignore_errors=True)


@contextlib.contextmanager
def guarded_file(path, *, inputs=(), force=False, field="--output", ours=None):
    """:func:`guarded_outputs` for one file: yields the staging path to write ``path``'s bytes to."""
    path = Path(path)
    check_output(path, inputs=inputs, force=force, field=field, ours=ours)
    with guarded_outputs(path.parent, inputs=inputs, force=force, field=field, ours=ours) as st:
        yield st / path.name


def write_output_text(path, text: str, **guard) -> Path:
    """Write ``text`` to ``path`` through the output guard (see :func:`guarded_file`)."""
    with guarded_file(path, **guard) as tmp:
        Path(tmp).write_text(text)
    return Path(path)
