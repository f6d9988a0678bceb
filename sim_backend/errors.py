"""Errors of the simulation package."""

from __future__ import annotations


class SimError(Exception):
    """Base class of :mod:`sim_backend` errors."""


class ModelConfigError(SimError, ValueError):
    """A vehicle-model parameter file that does not validate (names file, key path, expectation)."""
