"""Fixtures of the process-isolation attack tests."""

from __future__ import annotations

import os
import threading

import pytest
from isolation_helpers import open_fds


@pytest.fixture
def no_leaks():
    """Assert that the test leaks no descriptor and no thread."""
    if not os.path.isdir("/proc/self/fd"):
        pytest.skip("needs /proc")
    fds, threads = open_fds(), threading.active_count()
    yield
    assert threading.active_count() == threads
    assert open_fds() == fds
