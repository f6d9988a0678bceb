"""Hardware-in-the-loop tier: runs only against a real drone named by GROUNDSTATION_HIL_DRONE_IP."""

from __future__ import annotations

import os

import pytest


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    if os.environ.get("GROUNDSTATION_HIL_DRONE_IP"):
        return
    skip = pytest.mark.skip(reason="no real drone: set GROUNDSTATION_HIL_DRONE_IP to run tests/hil")
    for item in items:
        if "tests/hil" in str(item.fspath):
            item.add_marker(skip)
