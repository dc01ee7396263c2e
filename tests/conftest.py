"""Shared fixtures: every test gets its own data directory; the browser tests share one
Chromium session (tests/chromium.py). One torch thread per test process."""

from __future__ import annotations

import contextlib
import os
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

# pytest-xdist runs one worker per core (scripts/test.sh): a second torch (OpenMP) thread per
# worker only spins against the other worker and the servers' processes, which made the
# model tests several times slower (tests/test_train.py: 142 s with 2 threads, 21 s with 1,
# on a busy 2-core machine). Set before torch is imported; the servers and workers the tests
# start inherit it (runs set their own ``threads`` anyway). An explicit setting is kept.
for _var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")


def pytest_configure(config: pytest.Config) -> None:
    if "torch" in sys.modules:  # imported before this file (a plugin): the env came too late
        import torch

        torch.set_num_threads(int(os.environ["OMP_NUM_THREADS"]))


@pytest.fixture(autouse=True)
def _isolated_data_dir(
    tmp_path_factory: pytest.TempPathFactory, monkeypatch: pytest.MonkeyPatch
) -> Path:
    # Datasets recorded by one test are cached for the session, never in the user's directory.
    root = tmp_path_factory.getbasetemp() / "ilpo-data"
    monkeypatch.setenv("ILPO_DATA_DIR", str(root))
    return root


@pytest.fixture(scope="session")
def _chromium(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Any]:
    from chromium import new_driver

    driver = new_driver(tmp_path_factory.mktemp("chromium-profile"))
    try:
        yield driver
    finally:
        driver.quit()


@pytest.fixture(scope="module")
def browser(_chromium: Any) -> Iterator[Any]:
    """The session's Chromium (Selenium driver), blank and at the default size for this module;
    blank again after it, so the module's last page does not go on polling (its server gone)
    and redrawing its clocks while the other modules of this pytest worker run."""
    from chromium import reset

    yield reset(_chromium)
    with contextlib.suppress(Exception):  # a driver that died: the session fixture reports it
        _chromium.get("about:blank")


# Modules whose tests share an expensive module fixture (a server that trains runs, a real
# PostgreSQL, a browser session's pages) or hold the suite's longest tests: scheduled first so
# the two workers finish together, not one waiting on the last long module.
_FIRST = (
    "test_browser",
    "test_types",
    "test_app_ray",
    "test_app_postgres",
    "test_app_faults",
    "test_app_trust",
    "test_learning",
    "test_native",
)


def _module(item: pytest.Item) -> str:
    return item.nodeid.split("::", 1)[0]


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    # Under pytest-xdist (scripts/test.sh: one worker per core, --dist loadgroup) every module
    # is one work unit, so a module-scoped fixture (a server, its trained runs) is built once,
    # not once per worker that happens to receive one of its tests. The Ray tests share one
    # unit: two local Ray instances at once would contend for the machine's two cores.
    for item in items:
        if item.get_closest_marker("xdist_group") is None:
            group = "ray" if item.get_closest_marker("ray") else _module(item)
            item.add_marker(pytest.mark.xdist_group(group))
    stem = [Path(_module(item)).stem for item in items]
    rank = {
        id(item): next((i for i, p in enumerate(_FIRST) if s.startswith(p)), len(_FIRST))
        for item, s in zip(items, stem, strict=True)
    }
    items.sort(key=lambda item: rank[id(item)])  # stable: collection order within a rank
