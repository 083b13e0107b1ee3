"""Marker hygiene: ``-m "not shared"`` and ``-m "not debian"`` mean what they say.

Three checks that keep it true for tests written later:
- the guard in tests/conftest.py works: a test asking for ../shared/data or a Debian tool without
  the marker fails with the fix; a marked one skips with the reason when the data or tool is absent;
- with the shared data hidden, ``--collect-only -m "not shared"`` over the real suite selects no
  test whose fixtures lead to the shared data and no test parametrized over shared files (which
  would be an empty parameter set, i.e. a skip, instead of a deselection);
- no test module builds its own path to ../shared (conftest.py's fixtures and SHARED_DATA are the one
  way in, so the guard and the hidden-data collection see every use).
"""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
import xml.etree.ElementTree as ET

import pytest

from tests.helpers import REPO

SHARED_FIXTURES = {"shared_data", "shared_meshes", "shared_defective"}
MODULES = sorted(p.name for p in (REPO / "tests").glob("test_*.py"))
# modules exempt from the check (strict xfail: once fixed, the exemption must go); test_repair.py's
# shared/slow markers were added by the repair engineer (issue 21)
OWNED_ELSEWHERE: dict[str, str] = {}


def _module_params():
    return [pytest.param(m, marks=pytest.mark.xfail(strict=True, reason=OWNED_ELSEWHERE[m]))
            if m in OWNED_ELSEWHERE else m for m in MODULES]


def _pytest(args, cwd, env_extra, timeout=300):
    env = {**os.environ, **env_extra}
    env["PYTHONPATH"] = os.pathsep.join([str(REPO), env_extra.get("PYTHONPATH", ""), os.environ.get("PYTHONPATH", "")])
    return subprocess.run([sys.executable, "-m", "pytest", "-p", "no:cacheprovider", *args], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=timeout)


GUARDED = '''
import pytest
from tests.helpers import need_tool


def test_unmarked_shared(shared_meshes):
    pass


@pytest.fixture
def via_fixture(shared_data):
    return shared_data


def test_unmarked_via_fixture(via_fixture):
    pass


@pytest.mark.shared
def test_marked_shared(shared_defective):
    raise AssertionError("must skip: the data is hidden")


def test_unmarked_tool():
    need_tool("sh")


@pytest.mark.debian
def test_marked_missing_tool():
    need_tool("no-such-tool-wrinkleproc")
    raise AssertionError("must skip: no such tool")


@pytest.mark.debian
def test_marked_present_tool():
    assert need_tool("sh").endswith("sh")
'''


def test_guard_fails_unmarked_tests_and_skips_marked_ones(tmp_path):
    (tmp_path / "test_guarded.py").write_text(GUARDED)
    xml = tmp_path / "junit.xml"
    r = _pytest(["-p", "tests.conftest", "-c", str(REPO / "pyproject.toml"), "--rootdir", str(tmp_path),
                 f"--junitxml={xml}", str(tmp_path / "test_guarded.py")], tmp_path,
                {"WRINKLEPROC_TEST_SHARED_DATA": str(tmp_path / "hidden")})
    assert xml.exists(), r.stdout[-3000:] + r.stderr[-3000:]
    outcome = {}
    for case in ET.parse(xml).getroot().iter("testcase"):
        kids = {c.tag: (c.get("message") or "") + (c.text or "") for c in case}
        kind = next((k for k in ("error", "failure", "skipped") if k in kids), "passed")
        outcome[case.get("name")] = (kind, kids.get(kind, ""))
    for name, marker in (("test_unmarked_shared", "shared"), ("test_unmarked_via_fixture", "shared"),
                         ("test_unmarked_tool", "debian")):
        kind, msg = outcome[name]
        assert kind in ("error", "failure"), (name, outcome[name])
        assert f"is not marked @pytest.mark.{marker}" in msg, msg
    assert outcome["test_marked_shared"][0] == "skipped"
    assert "needs the team's development data" in outcome["test_marked_shared"][1]
    assert outcome["test_marked_missing_tool"][0] == "skipped"
    assert "no-such-tool-wrinkleproc" in outcome["test_marked_missing_tool"][1]
    assert outcome["test_marked_present_tool"][0] == "passed", outcome


PROBE = '''
import json, os


def pytest_collection_finish(session):
    items = [{"id": it.nodeid, "file": it.nodeid.split("::")[0], "fixtures": sorted(getattr(it, "fixturenames", [])),
              "marks": sorted({m.name for m in it.iter_markers()}),
              "skips": [str(m.kwargs.get("reason", m.args[0] if m.args else "")) for m in it.iter_markers("skip")]}
             for it in session.items]
    with open(os.environ["MARKER_PROBE_OUT"], "w") as fh:
        json.dump(items, fh)
'''


@pytest.fixture(scope="module")
def not_shared_collection(tmp_path_factory):
    """Items ``-m "not shared"`` selects from the real suite while the shared data is hidden."""
    d = tmp_path_factory.mktemp("probe")
    (d / "marker_probe.py").write_text(PROBE)
    out = d / "items.json"
    r = _pytest(["--collect-only", "-q", "-m", "not shared", "-p", "marker_probe", "tests"], REPO,
                {"WRINKLEPROC_TEST_SHARED_DATA": str(d / "hidden"), "MARKER_PROBE_OUT": str(out), "PYTHONPATH": str(d)})
    assert out.exists(), r.stdout[-3000:] + r.stderr[-3000:]
    items = json.loads(out.read_text())
    assert items and all("shared" not in it["marks"] for it in items)
    return items


@pytest.mark.slow
@pytest.mark.parametrize("module", _module_params())
def test_not_shared_selects_nothing_that_needs_the_shared_data(not_shared_collection, module):
    mine = [it for it in not_shared_collection if it["file"] == f"tests/{module}"]
    via_fixture = [it["id"] for it in mine if SHARED_FIXTURES & set(it["fixtures"])]
    assert not via_fixture, f"unmarked tests reaching ../shared/data through fixtures: {via_fixture}"
    # a parametrization over files of ../shared/data is empty without it: pytest turns it into a skip
    empty = [it["id"] for it in mine if any("empty parameter set" in s for s in it["skips"])]
    assert not empty, f"unmarked tests parametrized over data that is absent: {empty}"


@pytest.mark.parametrize("module", [m for m in MODULES if m != "test_markers.py"])
def test_no_module_builds_its_own_path_into_shared(module):
    """Only conftest.py knows where the data is (SHARED_DATA, overridable; the fixtures skip when it is absent)."""
    src = (REPO / "tests" / module).read_text()
    hits = [m.group(0) for m in re.finditer(r'["\']shared["\']\s*[/)]|/shared/data|\bSHARED\s*/|parents\[2\]', src)]
    assert not hits, f"{module} builds its own path to ../shared (use the shared_* fixtures): {hits}"
