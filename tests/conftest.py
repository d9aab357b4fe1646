"""What both Python suites share: the slow tests run first.

Under pytest-xdist each worker takes tests in collection order, so a slow test
collected last finishes alone while the other worker idles. Running the tests
marked ``slow`` first (longest-first scheduling, in their collection order) keeps
both workers busy to the end. The order of the other tests is unchanged.
"""

from __future__ import annotations

import pytest


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    items.sort(key=lambda item: item.get_closest_marker("slow") is None)
