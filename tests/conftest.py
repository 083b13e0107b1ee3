"""Shared fixtures: paths to ../shared/data (skipped with a reason when absent) and Debian tools.

Marker hygiene is enforced here, so that ``-m "not shared"`` and ``-m "not debian"`` mean what they
say: a test that asks for the shared data (a ``shared_*`` fixture, directly or through another
fixture) must be marked ``@pytest.mark.shared``, a test that asks for a Debian tool (``need_tool``)
must be marked ``@pytest.mark.debian``; otherwise it fails with the fix instead of running or
skipping.  ``WRINKLEPROC_TEST_SHARED_DATA`` points the fixtures at another copy of the data (a path
that does not exist hides it: tests/test_markers.py uses that).
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:  # `tests.helpers` below, also when pytest is started as `pytest`
    sys.path.insert(0, str(REPO))

from tests.helpers import current, need_tool, require_marker  # noqa: E402  (re-exported: one need_tool)

__all__ = ["REPO", "SHARED", "SHARED_DATA", "need_tool"]

SHARED = REPO.parent / "shared"
SHARED_DATA = Path(os.environ.get("WRINKLEPROC_TEST_SHARED_DATA") or SHARED / "data")
SHARED_FIXTURES = frozenset({"shared_data", "shared_meshes", "shared_defective"})


@pytest.hookimpl(tryfirst=True)
def pytest_runtest_setup(item):
    current["item"] = item  # need_tool() checks it; fixtures (also module-scoped ones) are set up for this item
    if SHARED_FIXTURES & set(getattr(item, "fixturenames", ())):  # the fixture closure
        require_marker(item, "shared", "the team's development data (../shared/data)")


def _need_shared() -> Path:
    if not SHARED_DATA.is_dir():
        pytest.skip(f"needs the team's development data at {SHARED_DATA} (not present on this machine)")
    return SHARED_DATA


@pytest.fixture(scope="session")
def shared_data() -> Path:
    return _need_shared()


@pytest.fixture(scope="session")
def shared_meshes(shared_data: Path) -> Path:
    return shared_data / "meshes"


@pytest.fixture(scope="session")
def shared_defective(shared_data: Path) -> Path:
    return shared_data / "defective"


@pytest.fixture(scope="session")
def repo_root() -> Path:
    return REPO
