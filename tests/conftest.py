"""Shared fixtures: EvoGym reference recordings shipped in tests/data."""

from pathlib import Path

import numpy as np
import pytest

DATA = Path(__file__).parent / "data"


@pytest.fixture(scope="session")
def openloop_ref():
    return np.load(DATA / "evogym_walker_openloop.npz")


@pytest.fixture(scope="session")
def closedloop_ref():
    return np.load(DATA / "evogym_walker_closedloop.npz")
