"""The data cache (cases 11 and 15, the manifest tracebacks): a fetch has an overall deadline and leaves
no temporary directory; an entry's manifest is checked (shape, types, paths) and so are files the
manifest does not name; an entry without a known hash says it is unverified."""

from __future__ import annotations

import importlib.util
import json
import threading
import time
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path

import pytest

from datasets import catalog
from datasets.catalog import Dataset
from datasets.errors import DataFetchError
from validation.cli import main

_spec = importlib.util.spec_from_file_location("catalog_tests",
                                               Path(__file__).parents[1] / "datasets" / "test_catalog.py")
_ct = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(_ct)
server, cache, add_entry, leftovers = _ct.server, _ct.cache, _ct.add_entry, _ct.leftovers


class Trickle:
    """Sends a body one byte every ``every`` seconds (a server that never quite stalls)."""

    def __init__(self, every: float):
        self.stop = threading.Event()
        outer = self

        class Handler(BaseHTTPRequestHandler):
            def log_message(self, *a):
                pass

            def do_GET(self):
                self.send_response(200)
                self.send_header("Content-Length", "100000")
                self.end_headers()
                for _ in range(100000):
                    if outer.stop.wait(every):
                        return
                    try:
                        self.wfile.write(b"x")
                        self.wfile.flush()
                    except OSError:
                        return

        self.httpd = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
        self.port = self.httpd.server_address[1]
        threading.Thread(target=self.httpd.serve_forever, daemon=True).start()

    def close(self):
        self.stop.set()
        self.httpd.shutdown()
        self.httpd.server_close()


def test_a_trickling_server_ends_at_the_deadline_and_leaves_nothing(cache, monkeypatch, capsys):
    t = Trickle(0.3)
    try:
        ds = Dataset(name="test-set", kind="mrclam", title="x", source="x", citation="x", size="x",
                     download="set.zip", url=f"http://127.0.0.1:{t.port}/set.zip", member="TestSet")
        monkeypatch.setitem(catalog.CATALOG, "test-set", ds)
        monkeypatch.setenv(catalog.DEADLINE_ENV, "2")
        t0 = time.monotonic()
        assert main(["data", "fetch", "test-set"]) == 2
        assert time.monotonic() - t0 < 20
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and "deadline" in err[0], err
        assert leftovers(cache) == []  # no .test-set.*.tmp directory
    finally:
        t.close()


def _entry(cache, monkeypatch, server):
    add_entry(monkeypatch, server)
    return catalog.fetch("test-set").parent


@pytest.mark.parametrize("doc", [
    {"sha256": {"TestSet/readme.txt": 12345}},
    {"sha256": [1, 2]},
    {"sha256": {"../../outside.txt": "0" * 64}},
    {"sha256": {"/etc/passwd": "0" * 64}},
    "[" * 100_000 + "]" * 100_000,
    [1, 2, 3],
])
def test_a_bad_manifest_is_one_line(cache, server, monkeypatch, capsys, doc):
    entry = _entry(cache, monkeypatch, server)
    (entry / catalog.MANIFEST).write_text(doc if isinstance(doc, str) else json.dumps(doc))
    with pytest.raises(DataFetchError, match="manifest"):
        catalog.locate("test-set")
    for argv in (["data", "list"], ["data", "fetch", "test-set"]):
        status = main(argv)
        out, err = capsys.readouterr()
        assert "Traceback" not in err
        if argv[1] == "fetch":
            assert status == 2 and len(err.strip().splitlines()) == 1, err
        else:
            assert "bad cache entry" in out + err


def test_an_extra_file_in_an_entry_is_named(cache, server, monkeypatch):
    entry = _entry(cache, monkeypatch, server)
    (entry / "TestSet" / "Robot9_Odometry.dat").write_text("0 0 0\n")
    with pytest.raises(DataFetchError, match="Robot9_Odometry.dat.*not in its manifest"):
        catalog.locate("test-set")


def test_an_entry_without_a_known_hash_says_it_is_unverified(cache, server, monkeypatch):
    _entry(cache, monkeypatch, server)
    assert "unverified" in catalog.describe("test-set")["status"]
