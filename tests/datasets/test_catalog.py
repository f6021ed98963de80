"""The data catalogue: locate, fetch against a local HTTP server on 127.0.0.1 (a fixture archive the
test writes), hashes known and recorded, and clean failures (exit 2, no half-written cache entry)."""

from __future__ import annotations

import hashlib
import io
import socket
import threading
import zipfile
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

import pytest

from datasets import catalog, load_course
from datasets.catalog import Dataset
from datasets.errors import DataFetchError
from validation.cli import main


def make_zip() -> bytes:
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as z:
        z.writestr("TestSet/Barcodes.dat", "# subject barcode\n1 5\n")
        z.writestr("TestSet/readme.txt", "fixture\n")
    return buf.getvalue()


class Server:
    """Serves ``files`` (name -> bytes); ``truncate`` (name -> remaining failures) sends half the body
    with the full Content-Length and closes the connection."""

    def __init__(self):
        self.files, self.truncate, self.requests = {}, {}, []
        outer = self

        class Handler(BaseHTTPRequestHandler):
            def log_message(self, *a):
                pass

            def do_GET(self):
                name = self.path.lstrip("/")
                outer.requests.append(name)
                if name not in outer.files:
                    self.send_error(404)
                    return
                body = outer.files[name]
                self.send_response(200)
                self.send_header("Content-Length", str(len(body)))
                self.end_headers()
                if outer.truncate.get(name, 0) > 0:
                    outer.truncate[name] -= 1
                    self.wfile.write(body[: len(body) // 2])
                    self.wfile.flush()
                    self.close_connection = True
                    return
                self.wfile.write(body)

        self.httpd = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
        self.port = self.httpd.server_address[1]
        self.thread = threading.Thread(target=self.httpd.serve_forever, daemon=True)
        self.thread.start()

    def url(self, name):
        return f"http://127.0.0.1:{self.port}/{name}"

    def close(self):
        self.httpd.shutdown()
        self.httpd.server_close()


@pytest.fixture()
def server():
    s = Server()
    yield s
    s.close()


@pytest.fixture()
def cache(tmp_path, monkeypatch):
    d = tmp_path / "cache"
    monkeypatch.setenv(catalog.CACHE_ENV, str(d))
    monkeypatch.setenv(catalog.PATH_ENV, str(tmp_path / "nodata"))
    monkeypatch.delenv(catalog.MIRROR_ENV, raising=False)
    monkeypatch.setattr(catalog, "DEV_DATA", tmp_path / "nodev")
    return d


def add_entry(monkeypatch, server, name="test-set", **kw):
    body = make_zip()
    server.files["set.zip"] = body
    ds = Dataset(name=name, kind="mrclam", title="fixture", source="test", citation="none", size="1 kB",
                 download="set.zip", url=server.url("set.zip"), member="TestSet", **kw)
    monkeypatch.setitem(catalog.CATALOG, name, ds)
    return ds, body


def leftovers(cache):
    return sorted(p.name for p in cache.iterdir()) if cache.exists() else []


def test_fetch_records_hashes_and_checks_them_afterwards(cache, server, monkeypatch, capsys):
    add_entry(monkeypatch, server)
    assert catalog.locate("test-set") is None
    path = catalog.fetch("test-set")
    assert path == cache / "test-set" / "TestSet" and (path / "Barcodes.dat").is_file()
    manifest = catalog.verify_entry(catalog.CATALOG["test-set"], cache / "test-set")
    assert set(manifest["sha256"]) == {"TestSet/Barcodes.dat", "TestSet/readme.txt"} and manifest["known"] == []
    assert leftovers(cache) == ["test-set"]
    assert catalog.fetch("test-set") == path and server.requests == ["set.zip"]  # cached: no second download
    assert main(["data", "path", "test-set"]) == 0
    assert capsys.readouterr().out.strip() == str(path)
    # a file changed after the download: every later use refuses the entry, naming dataset and file
    (path / "readme.txt").write_text("tampered\n")
    with pytest.raises(DataFetchError, match="readme.txt") as e:
        catalog.locate("test-set")
    assert "test-set" in str(e.value)
    assert main(["data", "path", "test-set"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "test-set" in err[0] and "sha256" in err[0]
    (path / "readme.txt").unlink()
    with pytest.raises(DataFetchError, match="missing"):
        catalog.locate("test-set")


def test_known_hashes_are_checked(cache, server, monkeypatch):
    body = make_zip()
    good = hashlib.sha256(body).hexdigest()
    add_entry(monkeypatch, server, sha256={"set.zip": good,
                                           "TestSet/Barcodes.dat": hashlib.sha256(b"# subject barcode\n1 5\n")
                                           .hexdigest()})
    catalog.fetch("test-set")
    assert catalog.verify_entry(catalog.CATALOG["test-set"], cache / "test-set")["known"] == ["TestSet/Barcodes.dat"]


def test_bad_download_hash(cache, server, monkeypatch, capsys):
    add_entry(monkeypatch, server, sha256={"set.zip": "0" * 64})
    with pytest.raises(DataFetchError, match="sha256"):
        catalog.fetch("test-set")
    assert leftovers(cache) == []
    assert main(["data", "fetch", "test-set"]) == 2
    assert len(capsys.readouterr().err.strip().splitlines()) == 1


def test_bad_file_hash_inside_the_archive(cache, server, monkeypatch):
    add_entry(monkeypatch, server, sha256={"TestSet/readme.txt": "f" * 64})
    with pytest.raises(DataFetchError, match="readme.txt"):
        catalog.fetch("test-set")
    assert leftovers(cache) == []


def test_truncated_download_leaves_nothing(cache, server, monkeypatch):
    add_entry(monkeypatch, server)
    server.truncate["set.zip"] = 5
    with pytest.raises(DataFetchError, match="cannot download"):
        catalog.fetch("test-set")
    assert leftovers(cache) == []


def test_interrupted_download_then_fetch_again(cache, server, monkeypatch):
    """An interrupted download leaves no entry; the next fetch downloads afresh and completes."""
    add_entry(monkeypatch, server)
    server.truncate["set.zip"] = 1
    with pytest.raises(DataFetchError):
        catalog.fetch("test-set")
    assert leftovers(cache) == []
    path = catalog.fetch("test-set")
    assert (path / "Barcodes.dat").is_file() and leftovers(cache) == ["test-set"]


def test_no_network(cache, monkeypatch, capsys):
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()  # nothing listens there
    ds = Dataset(name="test-set", kind="mrclam", title="x", source="x", citation="x", size="x", download="set.zip",
                 url=f"http://127.0.0.1:{port}/set.zip", member="TestSet")
    monkeypatch.setitem(catalog.CATALOG, "test-set", ds)
    with pytest.raises(DataFetchError, match="cannot download"):
        catalog.fetch("test-set")
    assert leftovers(cache) == []
    assert main(["data", "fetch", "test-set"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "test-set" in err[0]


def test_http_error_and_mirror(cache, server, monkeypatch):
    ds, body = add_entry(monkeypatch, server)
    monkeypatch.setitem(catalog.CATALOG, "test-set", Dataset(**{**ds.__dict__, "url": server.url("gone.zip")}))
    with pytest.raises(DataFetchError, match="404"):
        catalog.fetch("test-set")
    monkeypatch.setenv(catalog.MIRROR_ENV, f"http://127.0.0.1:{server.port}/")
    assert (catalog.fetch("test-set") / "readme.txt").is_file()


def test_unknown_name_and_nothing_to_fetch(cache, capsys):
    with pytest.raises(DataFetchError, match="unknown dataset"):
        catalog.fetch("no-such-set")
    assert main(["data", "fetch", "no-such-set"]) == 2
    assert "unknown dataset" in capsys.readouterr().err
    with pytest.raises(DataFetchError, match="nothing to fetch"):
        catalog.fetch("bailey-smallmap")


SYNTHETIC_MAP = (b"#type columns rows\nlm 2 3\n1.5 -2.0\n10.0 4.25\n-3.0 7.0\n\nwp 2 2\n0.0 10.0\n"
                 b"10.0 10.0\n")  # not Bailey's data: the repository holds no third-party data


def test_bailey_webmap_is_fetched_from_its_public_source_with_a_known_sha256(cache, server, monkeypatch, capsys):
    """The entry names a public, commit-pinned URL and the file's sha256; the download (served here by a local
    mirror: no network) is refused when it does not match, and a matching one loads as the course."""
    import hashlib

    from datasets.courses import load_course

    ds = catalog.get("bailey-webmap")
    assert ds.url.startswith("https://raw.githubusercontent.com/") and len(ds.url.split("/")[5]) == 40
    assert len(ds.sha256[ds.download]) == 64
    server.files[ds.download] = SYNTHETIC_MAP
    monkeypatch.setenv(catalog.MIRROR_ENV, f"http://127.0.0.1:{server.port}/")
    with pytest.raises(DataFetchError, match="sha256"):
        catalog.fetch("bailey-webmap")
    assert leftovers(cache) == []  # nothing half-written
    good = hashlib.sha256(SYNTHETIC_MAP).hexdigest()
    monkeypatch.setitem(catalog.CATALOG, "bailey-webmap", Dataset(**{**ds.__dict__, "sha256": {ds.download: good}}))
    assert main(["data", "fetch", "bailey-webmap"]) == 0
    path = catalog.locate("bailey-webmap")
    assert path.name == "example_webmap.mat" and str(path) in capsys.readouterr().out
    course = load_course("bailey-webmap")
    assert course.landmarks.shape == (3, 2) and course.waypoints.shape == (2, 2)
    assert course.landmarks[1].tolist() == [10.0, 4.25]


def test_missing_course_error_names_the_fetch_and_the_environment(cache, capsys):
    from validation.profiles import load_profile

    with pytest.raises(Exception, match="data fetch bailey-webmap") as e:
        load_profile("paper")  # the paper's course is Bailey's webmap: refused without it, never the default
    assert catalog.PATH_ENV in str(e.value) and catalog.CACHE_ENV in str(e.value)
    assert main(["sweep", "--profile", "paper", "-o", str(cache.parent / "paper")]) == 2
    assert "data fetch bailey-webmap" in capsys.readouterr().err
    assert not (cache.parent / "paper").exists()


def test_list_names_every_dataset(cache, capsys):
    assert main(["data", "list"]) == 0
    out = capsys.readouterr().out
    for name in ("bailey-webmap", "mrclam-1", "mrclam-9", "victoria-park"):
        assert name in out
    assert set(catalog.CATALOG) >= {f"mrclam-{i}" for i in range(1, 10)}
    # Victoria Park comes with the gtsam wheel
    pytest.importorskip("gtsam")
    assert catalog.locate("victoria-park").name == "victoria_park.txt"
    assert catalog.fetch("victoria-park") == catalog.locate("victoria-park")


def test_local_copies_and_names_in_course_and_data_options(tmp_path, monkeypatch):
    """--course bailey-webmap and --data mrclam-N resolve through the catalogue; a path still works."""
    data = tmp_path / "data"
    (data / "courses").mkdir(parents=True)
    (data / "courses" / "bailey_webmap.json").write_text(
        '{"name": "bailey_webmap", "landmarks": [[1, 2], [3, 4]], "waypoints": [[0, 10], [10, 10]]}')
    monkeypatch.setenv(catalog.CACHE_ENV, str(tmp_path / "cache"))
    monkeypatch.setenv(catalog.PATH_ENV, str(data))
    c = load_course("bailey-webmap")
    assert c.name == "bailey_webmap" and c.landmarks.shape == (2, 2)
    assert load_course(data / "courses" / "bailey_webmap.json").name == "bailey_webmap"
    from datasets.mrclam import resolve_data_dir

    monkeypatch.setattr(catalog, "DEV_DATA", tmp_path / "nodev")
    with pytest.raises(DataFetchError, match="data fetch mrclam-2"):
        resolve_data_dir("mrclam-2")
    (data / "mrclam" / "MRCLAM_Dataset2").mkdir(parents=True)
    assert resolve_data_dir("mrclam-2") == (data / "mrclam" / "MRCLAM_Dataset2").resolve()
