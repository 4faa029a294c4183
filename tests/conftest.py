"""Shared fixtures: small synthetic grids and fields, seeded generators."""

from __future__ import annotations

import numpy as np
import pytest


@pytest.fixture
def rng():
    """A seeded generator, new for every test."""
    return np.random.default_rng(20261213)
