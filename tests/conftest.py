"""Shared pytest configuration: the top SH order option and deterministic seeds."""

import numpy as np
import pytest


def pytest_addoption(parser):
    parser.addoption("--sh-order", type=int, default=16,
                     help="highest SH order the basis tests check (default 16)")


@pytest.fixture
def sh_order(request):
    return request.config.getoption("--sh-order")


@pytest.fixture
def rng():
    """A seeded generator: every test that draws random numbers is deterministic."""
    return np.random.default_rng(20021)

