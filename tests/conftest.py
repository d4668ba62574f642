"""Shared fixtures: EvoGym reference recordings shipped in tests/data; hypothesis profiles."""

import os
from pathlib import Path

import numpy as np
import pytest
from hypothesis import settings

# property tests: a small fixed budget keeps the default suite fast; HYPOTHESIS_PROFILE=long
# draws many more examples
settings.register_profile("default", max_examples=15, deadline=None, derandomize=True)
settings.register_profile("long", max_examples=2000, deadline=None)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "default"))

DATA = Path(__file__).parent / "data"


@pytest.fixture(scope="session")
def openloop_ref():
    return np.load(DATA / "evogym_walker_openloop.npz")


@pytest.fixture(scope="session")
def closedloop_ref():
    return np.load(DATA / "evogym_walker_closedloop.npz")
