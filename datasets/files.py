"""Files of the suite: atomic writing (a temporary name in the same directory, then ``os.replace``)
and the guarded reading of ``.npz`` archives with a JSON header (logs, estimates)."""

from __future__ import annotations

import contextlib
import errno
import json
import os
import tempfile
import zipfile
from pathlib import Path

import numpy as np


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


def read_npz(path, error_cls):
    """Every array of the ``.npz`` at ``path`` (no pickles); ``error_cls`` names the file and array."""
    path = Path(path)
    if not path.exists():
        raise error_cls("no such file", path=path)
    try:
        z = np.load(path, allow_pickle=False)
    except (zipfile.BadZipFile, EOFError, OSError, ValueError, KeyError) as e:
        raise error_cls(f"not a readable .npz file ({type(e).__name__}: {e})", path=path) from None
    if not isinstance(z, np.lib.npyio.NpzFile):  # a bare .npy array
        raise error_cls(f"not a .npz archive (a single {type(z).__name__})", path=path)
    out = {}
    with z:
        for name in z.files:
            try:
                out[name] = z[name]
            except (zipfile.BadZipFile, EOFError, OSError, ValueError, KeyError) as e:
                raise error_cls(f"unreadable array ({type(e).__name__}: {e})", path=path, field=name) from None
    return out


def parse_json_header(arr, path, error_cls):
    if arr.ndim != 0 or arr.dtype.kind not in "US":
        raise error_cls(f"must be a 0-d string array holding JSON, got dtype {arr.dtype} shape {arr.shape}",
                        path=path, field="header")
    try:
        return json.loads(str(arr[()]))
    except json.JSONDecodeError as e:
        raise error_cls(f"not valid JSON ({e.msg} at column {e.colno})", path=path, field="header") from None
