"""Test helper for the file readers' refusals: one error naming the file, the field and the record."""

from __future__ import annotations

import pytest


def refused(load, error, path, field, record=None):
    """``load(path)`` raises ``error`` with this field (and record) on one line naming the file; return the error."""
    with pytest.raises(error) as e:
        load(path)
    err = e.value
    assert err.field == field, f"expected field {field!r}, got {err.field!r}: {err}"
    assert err.record == record, f"expected record {record!r}, got {err.record!r}: {err}"
    msg = str(err)
    assert str(path) in msg, msg
    if field is not None:
        assert repr(field) in msg, msg
    if record is not None:
        assert f"record {record}" in msg, msg
    assert "\n" not in msg
    return err
