"""The catalogue of external datasets: what each is, where it comes from, where it is on this machine.

Every dataset the suite knows has an entry (:data:`CATALOG`): a name (``bailey-webmap``,
``mrclam-6``, ``victoria-park``, ...), what it is, its documented home and citation or licence, its
size, the file to download (if any) and the sha256 of the files where known. The download URLs and
homes are data (the datasets' documented sources); nothing is fetched unless asked.

Where a dataset is looked for, in order (:func:`locate`):

1. the user's data cache, ``pooch.os_cache("fastslam-bench")/<name>`` (``FASTSLAM_BENCH_DATA_DIR``
   overrides the cache directory), filled by :func:`fetch`;
2. a local copy in a data directory: every directory of ``FASTSLAM_BENCH_DATA_PATH``
   (``os.pathsep``-separated) and the development tree's ``../shared/data``, at the entry's
   ``local`` paths (e.g. ``courses/bailey_webmap.json``, ``mrclam/MRCLAM_Dataset6``);
3. for Victoria Park, the copy inside the gtsam wheel (nothing to fetch).

**Fetch** (:func:`fetch`): the entry's file is downloaded with pooch from its URL (or from
``FASTSLAM_BENCH_DATA_URL/<file name>`` when that variable names a mirror) into a temporary
directory inside the cache directory, checked against its sha256 where one is known, unpacked
(``.zip``; members must stay inside the entry), every unpacked file checked against its known
sha256, and the hashes of all files written to the entry's manifest ``.fastslam-bench.json``; only
then is the directory renamed to ``<cache>/<name>``, so an interrupted, truncated or corrupt download
never leaves a half-written cache entry (the temporary directory is removed; fetching again starts
the download afresh). Files without a known hash have theirs recorded on this first download, and
every later :func:`locate` of the entry checks every file against the manifest: a changed or missing
file is an error naming the dataset and the file.

Errors (:class:`~datasets.errors.DataFetchError`, a BenchError: one line, exit 2 on the command line):
an unknown name, nothing to fetch, no network or an HTTP error, a bad hash, a truncated download, a
cache entry whose files no longer match their hashes.
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import tempfile
import zipfile
from dataclasses import dataclass, field
from pathlib import Path

from .errors import DataFetchError
from .files import file_sha256 as sha256_file

MANIFEST = ".fastslam-bench.json"
CACHE_ENV = "FASTSLAM_BENCH_DATA_DIR"
PATH_ENV = "FASTSLAM_BENCH_DATA_PATH"
MIRROR_ENV = "FASTSLAM_BENCH_DATA_URL"
DEADLINE_ENV = "FASTSLAM_BENCH_FETCH_DEADLINE"
#: Every network read of a fetch is bounded: no data for READ_TIMEOUT_S, or the whole download taking
#: longer than the deadline (FASTSLAM_BENCH_FETCH_DEADLINE seconds, default FETCH_DEADLINE_S), ends it.
READ_TIMEOUT_S = 30.0
FETCH_DEADLINE_S = 1800.0
DEV_DATA = Path(__file__).resolve().parents[1] / ".." / "shared" / "data"

_BAILEY_HOME = "https://openslam-org.github.io/bailey-slam.html"
_BAILEY_RAW = ("https://raw.githubusercontent.com/OpenSLAM-org/openslam_bailey-slam/"
               "2b4c1fcafac9759612d1af6a4f4807a8626b0f95/ekfslam_v2/")
_BAILEY_CITE = ("Tim Bailey's SLAM simulators (OpenSLAM bailey-slam, 2004); see the page for the licence; "
                "T. Bailey et al., Consistency of the FastSLAM algorithm, ICRA 2006")
# Bailey's example_webmap.mat is not in the OpenSLAM repository; its public copy is the text form of the C++ port
# bushuhui/fastslam (coordinates to 4 decimals), pinned to a commit; the sha256 is that file's.
_WEBMAP_URL = ("https://raw.githubusercontent.com/bushuhui/fastslam/"
               "3786e0d776a268866c520ef7b7b96930d6e985ac/example_webmap.mat")
_WEBMAP_SHA256 = "a43b145c562210937d88466a1b44792c0843c62aaa462dd2c60892ca6fc68b4a"
_MRCLAM_HOME = "http://asrl.utias.utoronto.ca/datasets/mrclam/"
_MRCLAM_CITE = ("K. Y. K. Leung, Y. Halpern, T. D. Barfoot and H. H. T. Liu, The UTIAS Multi-Robot Cooperative "
                "Localization and Mapping Dataset, IJRR 30(8), 2011")


@dataclass(frozen=True)
class Dataset:
    """One catalogue entry."""

    name: str
    kind: str  # "course" (a landmark/waypoint map), "mrclam" (a dataset directory), "victoria" (a file)
    title: str
    source: str  # the documented home
    citation: str  # licence or citation
    size: str  # approximate, as documented or measured
    download: str | None = None  # file name of the download (None: nothing to fetch)
    url: str | None = None  # where it is downloaded from
    sha256: dict = field(default_factory=dict)  # file (relative to the entry; the download itself) -> sha256
    member: str = ""  # what ``path`` gives inside the cache entry ("" = the entry directory)
    local: tuple = ()  # paths of a local copy, relative to a data directory
    notes: str = ""


def _bailey(stem: str, title: str, mat: str | None, local_json: str, size: str, url: str | None = None,
            sha256: dict | None = None, notes: str | None = None) -> Dataset:
    return Dataset(
        name=f"bailey-{stem}", kind="course", title=title, source=_BAILEY_HOME, citation=_BAILEY_CITE, size=size,
        download=mat, url=url or (None if mat is None else _BAILEY_RAW + mat), member=mat or "",
        local=(f"courses/{local_json}",), sha256=sha256 or {},
        notes=notes if notes is not None else "" if mat else
        "no download source known for this map (it is not in the OpenSLAM repository); use a local copy "
        "(converted JSON)")


def _mrclam(i: int) -> Dataset:
    notes = {9: "has barriers that occlude measurements"}.get(i, "")
    return Dataset(
        name=f"mrclam-{i}", kind="mrclam", title=f"UTIAS MRCLAM Dataset {i}: five robots, 15 landmarks, Vicon truth",
        source=_MRCLAM_HOME, citation=_MRCLAM_CITE, size="about 25 MB unpacked" if i == 6 else "unknown",
        download=f"MRCLAM_Dataset{i}.zip", url=f"{_MRCLAM_HOME}MRCLAM_Dataset{i}.zip",
        member=f"MRCLAM_Dataset{i}", local=(f"mrclam/MRCLAM_Dataset{i}",), notes=notes)


CATALOG: dict[str, Dataset] = {d.name: d for d in [
    _bailey("webmap", "Bailey's example_webmap.mat: 35 landmarks, 17 waypoints (the paper's course)",
            "example_webmap.mat", "bailey_webmap.json", "1 kB (text map; 3 kB as JSON)", url=_WEBMAP_URL,
            sha256={"example_webmap.mat": _WEBMAP_SHA256},
            notes="fetched from a public text copy (bushuhui/fastslam, coordinates to 4 decimals; a local converted "
                  "JSON keeps full precision and is used when present and nothing was fetched)"),
    _bailey("smallmap", "Bailey's example_smallmap.mat", None, "bailey_smallmap.json", "2 kB (JSON)"),
    _bailey("densemap", "Bailey's example_densemap.mat: 135 landmarks, 17 waypoints", "example_densemap.mat",
            "bailey_densemap.json", "8 kB (JSON)"),
    _bailey("linemap", "Bailey's example_linemap.mat: 27 landmarks, 4 waypoints", "example_linemap.mat",
            "bailey_linemap.json", "2 kB (JSON)"),
    *[_mrclam(i) for i in range(1, 10)],
    Dataset(name="victoria-park", kind="victoria",
            title="Victoria Park (gtsam's victoria_park.txt): 6 969 poses, 151 trees, odometry and laser sightings",
            source="https://github.com/borglab/gtsam (examples/Data/victoria_park.txt)",
            citation="J. Guivant and E. Nebot, Optimization of the simultaneous localization and map building "
                     "algorithm for real time implementation, IEEE T-RA 17(3), 2001; GTSAM (BSD licence)",
            size="685 kB", notes="ships with the gtsam wheel: nothing to fetch"),
]}


def get(name: str) -> Dataset:
    if name not in CATALOG:
        raise DataFetchError(f"unknown dataset {name!r} (known: {', '.join(CATALOG)})", field="dataset")
    return CATALOG[name]


def cache_dir() -> Path:
    env = os.environ.get(CACHE_ENV)
    if env:
        return Path(env)
    import pooch

    return Path(pooch.os_cache("fastslam-bench"))


def data_dirs() -> list[Path]:
    dirs = [Path(p) for p in os.environ.get(PATH_ENV, "").split(os.pathsep) if p]
    return dirs + [DEV_DATA]


def _files(root: Path) -> list[str]:
    return sorted(str(p.relative_to(root)) for p in root.rglob("*") if p.is_file() and p.name != MANIFEST)


_HEX = frozenset("0123456789abcdef")


def read_manifest(ds: Dataset, entry: Path) -> dict:
    """The manifest of a cache entry, checked: a bounded regular JSON file holding ``sha256``, an
    object of relative paths inside the entry (no ``..``, not absolute) to 64-digit hex digests."""
    from .files import parse_json, read_input_text

    def bad(why):
        return DataFetchError(f"cache entry's manifest {why} (remove the entry and fetch again)", path=entry / MANIFEST,
                              field=ds.name)

    try:
        manifest = parse_json(read_input_text(entry / MANIFEST, limit=1 << 22, error_cls=DataFetchError,
                                              what="manifest"))
    except DataFetchError as e:
        raise bad(f"is unreadable: {e.detail}") from None
    except ValueError as e:
        raise bad(f"is {e}") from None
    recorded = manifest.get("sha256") if isinstance(manifest, dict) else None
    if not isinstance(recorded, dict):
        raise bad("has no object 'sha256'")
    for rel, digest in recorded.items():
        parts = Path(rel).parts
        if not rel or Path(rel).is_absolute() or ".." in parts or rel == MANIFEST:
            raise bad(f"names {rel[:60]!r}, not a file inside the entry")
        if not (isinstance(digest, str) and len(digest) == 64 and set(digest) <= _HEX):
            raise bad(f"holds {str(digest)[:40]!r} for {rel[:60]!r}, not a sha256")
    return manifest


def verify_entry(ds: Dataset, entry: Path) -> dict:
    """Check a cache entry's files against its manifest and the catalogue's known hashes: every file
    of the manifest present and matching, and no file in the entry that the manifest does not name.
    (Where the catalogue knows no hash, the manifest's were recorded at the first download: a file
    edited together with its manifest entry cannot be told from the original; :func:`describe` says
    so.)"""
    manifest = read_manifest(ds, entry)
    recorded = manifest["sha256"]
    extra = sorted(set(_files(entry)) - set(recorded))
    if extra:
        raise DataFetchError(f"file {extra[0]} of the cache entry is not in its manifest (remove the entry and "
                             "fetch again)", path=entry, field=ds.name)
    for rel, digest in recorded.items():
        p = entry / rel
        if not p.is_file():
            raise DataFetchError(f"file {rel} of the cache entry is missing (remove the entry and fetch again)",
                                 path=entry, field=ds.name)
        got = sha256_file(p)
        want = ds.sha256.get(rel, digest)
        if got != want:
            raise DataFetchError(f"file {rel} does not match its sha256 (expected {want[:16]}..., got {got[:16]}...; "
                                 f"remove the entry and fetch again)", path=entry, field=ds.name)
    return manifest


def locate(name: str, check: bool = True) -> Path | None:
    """Where dataset ``name`` is on this machine (None: nowhere). A cache entry is checked first."""
    ds = get(name)
    entry = cache_dir() / ds.name
    if entry.is_dir():
        if check:
            verify_entry(ds, entry)
        return entry / ds.member if ds.member else entry
    for d in data_dirs():
        for rel in ds.local:
            p = d / rel
            if p.exists():
                return p.resolve()
    if ds.kind == "victoria":
        try:
            from .victoria import default_path

            p = default_path()
        except Exception:  # gtsam missing or without the file
            return None
        return p if p.is_file() else None
    return None


def require(name: str) -> Path:
    """Like :func:`locate`, but a missing dataset is an error saying how to get it."""
    p = locate(name)
    if p is None:
        ds = get(name)
        how = f"fastslam-bench data fetch {name}" if ds.url else f"a local copy ({ds.source})"
        where = ", ".join(ds.local) or ds.name
        raise DataFetchError(f"dataset not present (get it with {how}, or put a copy at {where} under a directory "
                             f"of ${PATH_ENV}; the cache is ${CACHE_ENV}, default {cache_dir()})", field=name)
    return p


def fetch_deadline() -> float:
    raw = os.environ.get(DEADLINE_ENV)
    try:
        v = FETCH_DEADLINE_S if raw is None else float(raw)
    except ValueError:
        v = float("nan")
    if not (v > 0 and v < float("inf")):
        raise DataFetchError(f"must be a positive number of seconds, got {raw!r}", field=DEADLINE_ENV)
    return v


def _deadline_downloader(deadline: float):
    """A pooch downloader (``downloader(url, output_file, pooch)``) whose every socket read waits at most
    READ_TIMEOUT_S and never past the overall ``deadline`` (seconds from the start): a server that
    trickles one byte every few seconds ends the fetch at the deadline, not never."""
    import time

    def download(url, output_file, pooch_obj=None, check_only=False):
        import requests
        import urllib3

        t_end = time.monotonic() + deadline
        try:
            wait = min(READ_TIMEOUT_S, deadline)
            with requests.get(url, stream=True, timeout=(wait, wait)) as r:
                r.raise_for_status()
                sock = getattr(getattr(r.raw, "connection", None), "sock", None)
                own = isinstance(output_file, str | os.PathLike)
                f = open(output_file, "wb") if own else output_file
                try:
                    while True:
                        left = t_end - time.monotonic()
                        if left <= 0:
                            raise DataFetchError(f"cannot download {url}: not finished within the deadline of "
                                                 f"{deadline:g} s ({DEADLINE_ENV})")
                        if sock is not None:
                            sock.settimeout(min(READ_TIMEOUT_S, left))
                        chunk = r.raw.read1(1 << 16)
                        if not chunk:
                            break
                        f.write(chunk)
                finally:
                    if own:
                        f.close()
        except (urllib3.exceptions.ReadTimeoutError, TimeoutError) as e:
            if time.monotonic() >= t_end:
                raise DataFetchError(f"cannot download {url}: not finished within the deadline of {deadline:g} s "
                                     f"({DEADLINE_ENV})") from None
            raise requests.exceptions.Timeout(str(e)) from None
        except urllib3.exceptions.HTTPError as e:  # a connection broken mid-body, a short body
            raise requests.exceptions.ChunkedEncodingError(str(e)) from None

    return download


def download_url(ds: Dataset) -> str:
    mirror = os.environ.get(MIRROR_ENV)
    if mirror:
        return mirror.rstrip("/") + "/" + ds.download
    return ds.url


def _unzip(archive: Path, dest: Path, ds: Dataset) -> None:
    try:
        with zipfile.ZipFile(archive) as z:
            for info in z.infolist():
                target = (dest / info.filename).resolve()
                if not str(target).startswith(str(dest.resolve()) + os.sep) and target != dest.resolve():
                    raise DataFetchError(f"archive member {info.filename!r} would land outside the entry",
                                         path=archive, field=ds.name)
            z.extractall(dest)
    except (zipfile.BadZipFile, EOFError, OSError) as e:
        from .files import is_environment_fault

        if is_environment_fault(e):  # a full disk while unpacking is not a bad archive
            raise
        raise DataFetchError(f"not a readable zip archive ({type(e).__name__}: {e})", path=archive,
                             field=ds.name) from None


def fetch(name: str, progress: bool = False) -> Path:
    """Download, check and unpack dataset ``name`` into the cache; return what :func:`locate` returns.

    An entry already in the cache is checked against its manifest and returned."""
    ds = get(name)
    if ds.download is None:
        where = locate(name, check=False)
        if ds.kind == "victoria" and where is not None:
            return where
        raise DataFetchError(f"nothing to fetch: {ds.notes or 'no download source known'}", field=name)
    root = cache_dir()
    entry = root / ds.name
    if entry.is_dir():
        verify_entry(ds, entry)
        return entry / ds.member if ds.member else entry
    root.mkdir(parents=True, exist_ok=True)
    url = download_url(ds)
    import pooch
    import requests

    pooch.get_logger().setLevel("WARNING")  # no "Downloading ..." lines: errors are one line, output the path
    tmp = Path(tempfile.mkdtemp(prefix=f".{ds.name}.", suffix=".tmp", dir=root))
    try:
        known = ds.sha256.get(ds.download)
        try:
            got = pooch.retrieve(url, known_hash=f"sha256:{known}" if known else None, fname=ds.download,
                                 path=tmp / ".download", progressbar=progress,
                                 downloader=_deadline_downloader(fetch_deadline()))
        except DataFetchError:
            raise
        except ValueError as e:  # pooch: hash mismatch
            raise DataFetchError(f"download does not match its sha256 ({str(e).splitlines()[0][:160]})",
                                 field=name) from None
        except requests.exceptions.HTTPError as e:
            raise DataFetchError(f"cannot download {url}: {e} (a mirror: ${MIRROR_ENV})", field=name) from None
        except (requests.exceptions.ConnectionError, requests.exceptions.Timeout) as e:
            kind = "connection broken" if isinstance(e, requests.exceptions.ChunkedEncodingError) else "no network?"
            raise DataFetchError(f"cannot download {url} ({kind}: {type(e).__name__}; a mirror: ${MIRROR_ENV}, a "
                                 f"local copy: ${PATH_ENV})", field=name) from None
        except requests.exceptions.RequestException as e:
            raise DataFetchError(f"cannot download {url} ({type(e).__name__}: {e})", field=name) from None
        got = Path(got)
        content = tmp / "entry"
        content.mkdir()
        if ds.download.endswith(".zip"):
            _unzip(got, content, ds)
        else:
            shutil.copyfile(got, content / ds.download)
        recorded = {}
        for rel in _files(content):
            digest = sha256_file(content / rel)
            want = ds.sha256.get(rel)
            if want is not None and digest != want:
                raise DataFetchError(f"file {rel} does not match its sha256 (expected {want[:16]}..., got "
                                     f"{digest[:16]}...)", field=name)
            recorded[rel] = digest
        if ds.member and not (content / ds.member).exists():
            raise DataFetchError(f"the download holds no {ds.member}", field=name)
        manifest = {"dataset": ds.name, "url": url, "download_sha256": sha256_file(got), "sha256": recorded,
                    "known": sorted(k for k in recorded if k in ds.sha256)}
        (content / MANIFEST).write_text(json.dumps(manifest, indent=1, sort_keys=True))
        os.replace(content, entry)  # the entry appears complete, or not at all
    finally:
        with contextlib.suppress(OSError):
            shutil.rmtree(tmp)
    return entry / ds.member if ds.member else entry


def describe(name: str) -> dict:
    """The catalogue entry with where it is on this machine (for ``data list``)."""
    ds = get(name)
    try:
        where = locate(name)
        status = "present" if where is not None else "absent"
    except DataFetchError as e:
        where, status = None, f"bad cache entry: {e.detail}"
    if status == "present" and (cache_dir() / ds.name).is_dir() and not ds.sha256:
        status = "present (unverified: the catalogue knows no sha256; checked against the first download's)"
    return {"name": ds.name, "kind": ds.kind, "title": ds.title, "source": ds.source, "citation": ds.citation,
            "size": ds.size, "download": ds.url, "status": status, "path": None if where is None else str(where),
            "notes": ds.notes}
