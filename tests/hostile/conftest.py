"""The hostile-input suite (issue 14): the case generator is ``hostile_cases.py`` beside this file.

Test modules here import it as ``hostile_cases`` (the import mode is importlib, so it is registered in
``sys.modules`` here, before the test modules are collected).
"""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import pytest

_spec = importlib.util.spec_from_file_location("hostile_cases", Path(__file__).with_name("hostile_cases.py"))
hostile_cases = importlib.util.module_from_spec(_spec)
sys.modules["hostile_cases"] = hostile_cases
_spec.loader.exec_module(hostile_cases)


@pytest.fixture(scope="session")
def fixtures(tmp_path_factory):
    """Valid files (course, log, estimate, MRCLAM directory) every case starts from."""
    return hostile_cases.Fixtures(tmp_path_factory.mktemp("hostile-fixtures"))
