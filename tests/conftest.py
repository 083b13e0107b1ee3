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
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest

from wrinkleproc.fileio import folder_fingerprint

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:  # `tests.helpers` below, also when pytest is started as `pytest`
    sys.path.insert(0, str(REPO))

from tests.helpers import current, need_tool, require_marker  # noqa: E402  (re-exported: one need_tool)

__all__ = ["REPO", "SHARED", "SHARED_DATA", "need_tool"]

SHARED = REPO.parent / "shared"
SHARED_DATA = Path(os.environ.get("WRINKLEPROC_TEST_SHARED_DATA") or SHARED / "data")
SHARED_FIXTURES = frozenset({"shared_data", "shared_meshes", "shared_defective"})


# pytest-xdist (`-n 2 --dist loadgroup` in pyproject.toml): each test file runs on one worker, so its
# module fixtures are built once; files that share a session fixture share a group (sample_batch).
XDIST_GROUPS = {"test_workflow.py": "nightly-batch", "test_slurm.py": "nightly-batch"}


@pytest.hookimpl(tryfirst=True)
def pytest_collection_modifyitems(config, items):
    for item in items:
        if item.get_closest_marker("xdist_group") is None:
            item.add_marker(pytest.mark.xdist_group(XDIST_GROUPS.get(item.path.name, item.path.name)))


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


@pytest.fixture(scope="session")
def sample_batch(tmp_path_factory) -> dict:
    """One local ``wrinkleproc nightly`` over a copy of the sample queue plus a rejected folder (dora-invalid)
    and a waiting one (eve-waiting: chen-close, the cheapest sample, without READY).  The run is the expensive
    part, so it is shared: tests/test_workflow.py asserts on it, tests/test_slurm.py compares the SLURM run's
    results with it."""
    root = tmp_path_factory.mktemp("nightly")
    queue, results = root / "queue", root / "results"
    queue.mkdir()
    for d in sorted((REPO / "samples" / "queue").iterdir()):
        shutil.copytree(d, queue / d.name)
    shutil.copytree(REPO / "samples" / "bad" / "dora-invalid", queue / "dora-invalid")
    shutil.copytree(REPO / "samples" / "queue" / "chen-close", queue / "eve-waiting")
    (queue / "eve-waiting" / "READY").unlink()
    before = folder_fingerprint(queue)
    cfg = root / "config.yaml"
    cfg.write_text(f"queue: {queue}\nresults: {results}\n")
    t0 = time.time()
    r = subprocess.run([sys.executable, "-m", "wrinkleproc", "nightly", "--cores", "2", "--config", str(cfg),
                        "--workdir", str(root)], capture_output=True, text=True, timeout=1200)
    return {"root": root, "queue": queue, "results": results, "cfg": cfg, "run": r, "before": before,
            "seconds": time.time() - t0}
