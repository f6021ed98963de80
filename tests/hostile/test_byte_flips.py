"""Property-based byte flipping of logs and estimates (hypothesis): whatever the damage, the command
line either reads the file (exit 0, nothing on stderr) or refuses it (exit 2, one stderr line, no
traceback); the input is never modified and nothing is written. A few hundred cases in the default
run, a few thousand in the slow profile."""

from __future__ import annotations

import hostile_cases as hc
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

DEFAULT = settings(max_examples=100, deadline=None, database=None, derandomize=True,
                   suppress_health_check=list(HealthCheck))
SLOW = settings(max_examples=1500, deadline=None, database=None, suppress_health_check=list(HealthCheck))


@st.composite
def damage(draw):
    """A list of (position as a fraction of the file, xor mask) and an optional truncation."""
    flips = draw(st.lists(st.tuples(st.floats(0, 1, exclude_max=True), st.integers(1, 255)), min_size=1,
                          max_size=6))
    cut = draw(st.one_of(st.none(), st.floats(0, 1)))
    return flips, cut


_HOT: dict = {}


def hot_spots(data: bytes) -> list:
    """Offsets of the archive's structure (zip signatures, .npy magics), computed once per file."""
    key = hash(data)
    if key not in _HOT:
        found = []
        for sig in (b"PK", b"\x93NUMPY"):
            i = data.find(sig)
            while i >= 0:
                found.append(i)
                i = data.find(sig, i + 1)
        _HOT[key] = sorted(found)
    return _HOT[key]


def damaged(data: bytes, dmg, zip_biased: bool) -> bytes:
    flips, cut = dmg
    b = bytearray(data)
    n = len(b)
    # half of the flips land in the archive's structure (local headers, central directory, .npy headers),
    # where damage is interesting, the rest anywhere
    hot = hot_spots(data) if zip_biased else []
    for k, (frac, mask) in enumerate(flips):
        if hot and k % 2 == 0:
            base = hot[int(frac * len(hot))]
            i = min(n - 1, base + int(frac * 997) % 64)
        else:
            i = int(frac * n)
        b[i] ^= mask
    if cut is not None:
        b = b[: int(cut * n)]
    return bytes(b)


def _check(fixtures, tmp_path, data, kind):
    d = tmp_path / f"flip-{abs(hash(data)) % 10**12}"
    d.mkdir()
    p = d / f"{kind}.npz"
    p.write_bytes(data)
    if kind == "log":
        argv = ["info", str(p)]
    else:
        (d / "log.npz").write_bytes(fixtures.log.read_bytes())
        argv = ["metrics", str(d / "log.npz"), str(p)]
    before = hc.snapshot(d)
    status, err, tb = hc.run_inprocess(argv)
    assert not tb, err[-2000:]
    assert hc.snapshot(d) == before
    if status == 0:
        assert err == ""
    else:
        assert status == 2, err
        assert len([ln for ln in err.splitlines() if ln.strip()]) == 1, err


@pytest.mark.parametrize("kind", ["log", "estimate"])
@DEFAULT
@given(dmg=damage())
def test_byte_flips(fixtures, tmp_path_factory, kind, dmg):
    src = (fixtures.log if kind == "log" else fixtures.est).read_bytes()
    _check(fixtures, tmp_path_factory.mktemp("f"), damaged(src, dmg, zip_biased=True), kind)


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["log", "estimate"])
@SLOW
@given(dmg=damage(), biased=st.booleans())
def test_byte_flips_many(fixtures, tmp_path_factory, kind, dmg, biased):
    src = (fixtures.log if kind == "log" else fixtures.est).read_bytes()
    _check(fixtures, tmp_path_factory.mktemp("f"), damaged(src, dmg, zip_biased=biased), kind)
