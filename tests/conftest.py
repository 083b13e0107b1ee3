"""Shared fixtures: paths to ../shared/data (skipped with a reason when absent)."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
SHARED = REPO.parent / "shared"
SHARED_DATA = SHARED / "data"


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


def need_tool(name: str) -> str:
    path = shutil.which(name)
    if not path:
        pytest.skip(f"needs the Debian tool `{name}` (apt-get install {name}); not installed here")
    return path


@pytest.fixture(scope="session")
def repo_root() -> Path:
    return REPO
