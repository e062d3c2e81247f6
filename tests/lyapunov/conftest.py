"""Shared fixtures: the double integrator and its synthesised ellipsoid (once per session)."""

from __future__ import annotations

import pytest

from bbverify.lyapunov import synthesize_lyapunov
from bbverify.lyapunov.scene import double_integrator


@pytest.fixture(scope="session")
def di_system():
    return double_integrator()


@pytest.fixture(scope="session")
def di_cert(di_system):
    return synthesize_lyapunov(di_system)
