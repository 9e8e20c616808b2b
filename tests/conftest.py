"""Fixtures shared by the tests."""

from __future__ import annotations

import warnings

import pytest


@pytest.fixture
def quiet():
    """Silence the checkers' advisory warnings (e.g. Dict observations are 'not a Box')."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        yield
