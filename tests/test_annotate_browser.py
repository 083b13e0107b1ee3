"""End to end: the annotation page in headless Chromium (Debian's /usr/bin/chromium) via Playwright.

An operator's session on a copy of a sample customer without landmarks, strokes or READY:
place every landmark on the photo (zoomed and panned) and on the scan views, drag and
remove one, draw a polyline and a freehand stroke, change presets, accept/reject
suggestions, save (once invalid: nothing written), mark ready -> ``wrinkleproc check``
accepts the folder and the saved points are where the test clicked.
"""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
import threading
from pathlib import Path

import numpy as np
import pytest

from tests.helpers import need_tool
from wrinkleproc.camera import Camera

REPO = Path(__file__).resolve().parents[1]
SAMPLE = REPO / "samples" / "queue" / "alice-frontal"
ARTIFACTS = REPO / "test-artifacts"
ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
        "--disable-background-networking", "--disable-component-update", "--disable-sync"]

pytestmark = [pytest.mark.slow, pytest.mark.debian]


@pytest.fixture(scope="module")
def browser():
    exe = need_tool("chromium")  # Debian's /usr/bin/chromium
    sync_api = pytest.importorskip("playwright.sync_api", reason="needs the playwright package (pip install playwright)")
    with sync_api.sync_playwright() as p:
        b = p.chromium.launch(executable_path=exe, args=ARGS)
        yield b
        b.close()


@pytest.fixture()
def customer(tmp_path):
    dest = tmp_path / "alice-frontal"
    shutil.copytree(SAMPLE, dest)
    for name in ("landmarks.json", "strokes.json", "READY"):
        (dest / name).unlink()
    # two suggestions from `wrinkleproc suggest`: one to accept, one to reject
    truth = json.loads((SAMPLE / "strokes.json").read_text())["wrinkles"]
    sugg = [dict(truth[2], id="forehead-s", confidence=0.9), dict(truth[6], id="crow-s", confidence=0.3)]
    (dest / "strokes.suggested.json").write_text(json.dumps({"wrinkles": sugg}))
    return dest


@pytest.fixture()
def server(customer):
    from wrinkleproc.annotate import serve

    srv = serve(customer, 0)
    t = threading.Thread(target=srv.serve_forever, daemon=True)
    t.start()
    yield srv
    srv.shutdown()
    srv.server_close()


def _page(browser, url):
    # bypass_csp: Playwright evaluates its wait predicates with eval, which the page's CSP forbids
    page = browser.new_page(viewport={"width": 1500, "height": 1000}, bypass_csp=True)
    errors = []
    page.on("pageerror", lambda e: errors.append(str(e)))
    page.goto(url)
    page.wait_for_selector("body[data-loaded='1']", timeout=60000)
    return page, errors


def _idle(page):
    page.wait_for_function("window.wp.busy() === 0", timeout=60000)


def _click_image(page, view, x, y):
    pos = page.evaluate("([v, x, y]) => window.wp.screenOf(v, x, y)", [view, x, y])
    box = page.locator({"photo": "#photo", "front": "#scan-front-view", "turned": "#scan-turned-view"}[view]).bounding_box()
    assert box["x"] < pos["x"] < box["x"] + box["width"] and box["y"] < pos["y"] < box["y"] + box["height"], \
        f"{view} point ({x}, {y}) is off the visible canvas"
    page.mouse.click(pos["x"], pos["y"])
    return pos


def test_operator_session_makes_a_ready_folder(browser, server, customer):
    import trimesh

    truth_lm = json.loads((SAMPLE / "landmarks.json").read_text())
    truth_st = {w["id"]: w for w in json.loads((SAMPLE / "strokes.json").read_text())["wrinkles"]}
    page, errors = _page(browser, server.url)
    names = page.evaluate("window.wp.S.info.names")
    assert page.locator("#next-photo").inner_text() == names[0]

    # zoom with the wheel about the face, pan with a right-drag: clicks must still land exactly
    box = page.locator("#photo").bounding_box()
    page.mouse.move(box["x"] + box["width"] / 2, box["y"] + box["height"] * 0.55)
    page.mouse.wheel(0, -100)
    page.wait_for_timeout(50)
    page.mouse.move(box["x"] + 300, box["y"] + 400)
    page.mouse.down(button="right")
    page.mouse.move(box["x"] + 290, box["y"] + 380, steps=3)
    page.mouse.up(button="right")
    scale = page.evaluate("window.wp.viewers().photo.scale")
    fit = min(box["width"] / 900, box["height"] / 1200)
    assert scale > fit * 1.1

    # photo landmarks in the guided order; the page names the next one each time
    for i, name in enumerate(names[:3]):
        assert page.locator("#next-photo").inner_text() == name
        _click_image(page, "photo", *truth_lm["photo"][name])
    # an early save is refused (too few landmarks): error in the page, nothing written
    page.click("#btn-save")
    _idle(page)
    assert page.locator("#messages .msg.error").count() >= 1
    assert "at least" in page.locator("#messages").inner_text()
    assert not (customer / "landmarks.json").exists()
    for name in names[3:]:
        assert page.locator("#next-photo").inner_text() == name
        _click_image(page, "photo", *truth_lm["photo"][name])
    assert page.locator("#next-photo").inner_text() == "all placed"

    # drag pronasale away and back, remove and re-place pogonion
    p0 = truth_lm["photo"]["pronasale"]
    a = page.evaluate("([x, y]) => window.wp.screenOf('photo', x, y)", p0)
    page.mouse.move(a["x"], a["y"])
    page.mouse.down()
    page.mouse.move(a["x"] + 15, a["y"] + 9, steps=4)
    page.mouse.up()
    moved = page.evaluate("window.wp.S.lm.photo.pronasale")
    assert np.linalg.norm(np.subtract(moved, p0)) > 5
    b = page.evaluate("([x, y]) => window.wp.screenOf('photo', x, y)", moved)
    page.mouse.move(b["x"], b["y"])
    page.mouse.down()
    page.mouse.move(a["x"], a["y"], steps=4)
    page.mouse.up()
    _click_image(page, "photo", *truth_lm["photo"]["pogonion"])  # selects it
    page.keyboard.press("Delete")
    assert "pogonion" not in page.evaluate("window.wp.S.lm.photo")
    assert page.locator("#next-photo").inner_text() == "pogonion"
    _click_image(page, "photo", *truth_lm["photo"]["pogonion"])

    # scan landmarks: the subject's left side on the turned view, the rest on the front view
    turned = {"exocanthion_l", "alare_l", "cheilion_l"}
    clicked = {}
    for name in names:
        view = "turned" if name in turned else "front"
        px = page.evaluate("([v, X]) => window.wp.project(v, X)", [view, truth_lm["scan"][name]])
        _click_image(page, view, *px)
        _idle(page)
        clicked[name] = (view, px)
    assert page.locator("#next-scan").inner_text() == "all placed"

    # strokes: a polyline along forehead-1 (every 6th point) and a freehand crow's foot
    page.click("nav.tabs button[data-mode=strokes]")
    poly = truth_st["forehead-1"]["points"][::6] + [truth_st["forehead-1"]["points"][-1]]
    for p in poly:
        _click_image(page, "photo", *p)
    page.keyboard.press("Enter")
    page.select_option("#f-preset", "forehead")
    page.fill("#f-alpha", "0.4")
    page.check("input[name=tool][value=freehand]")
    crow = np.asarray(truth_st["crowsfeet-l-1"]["points"], float)
    dense = np.concatenate([np.linspace(crow[i], crow[i + 1], 6, endpoint=False) for i in range(len(crow) - 1)]
                           + [crow[-1:]])
    start = page.evaluate("([x, y]) => window.wp.screenOf('photo', x, y)", dense[0].tolist())
    page.mouse.move(start["x"], start["y"])
    page.mouse.down()
    for q in dense[1:]:
        s = page.evaluate("([x, y]) => window.wp.screenOf('photo', x, y)", q.tolist())
        page.mouse.move(s["x"], s["y"])
    page.mouse.up()
    page.select_option("#f-preset", "crows_feet")
    # a nasolabial fold on the subject's right, drawn downwards: the cheek is on its right
    page.check("input[name=tool][value=polyline]")
    naso = truth_st["nasolabial-r"]["points"][::5] + [truth_st["nasolabial-r"]["points"][-1]]
    for p in naso:
        _click_image(page, "photo", *p)
    page.click("#btn-finish")
    page.select_option("#f-preset", "nasolabial")
    assert page.evaluate("window.wp.S.strokes[2].bulge") == truth_st["nasolabial-r"]["bulge"] == "right"
    # suggestions: accept the confident one, reject the other
    assert page.locator("#suggested-list li").count() == 2
    page.click("#suggested-list button[data-accept='0']")
    page.click("#suggested-list button[data-reject='1']")
    assert page.evaluate("window.wp.S.strokes.length") == 4

    page.click("#btn-save")
    _idle(page)
    assert page.locator("#messages .msg.error").count() == 0, page.locator("#messages").inner_text()
    page.click("#btn-ready")
    _idle(page)
    assert "READY written" in page.locator("#messages").inner_text()
    page.click("#btn-preview")
    _idle(page)
    page.wait_for_function("document.querySelectorAll('#residuals tbody tr').length > 0", timeout=60000)
    ARTIFACTS.mkdir(exist_ok=True)
    page.screenshot(path=str(ARTIFACTS / "annotate.png"))
    page.click("nav.tabs button[data-mode=strokes]")
    page.locator("#stroke-list li").nth(1).click()
    page.screenshot(path=str(ARTIFACTS / "annotate-strokes.png"))
    assert not errors, errors

    # the folder passes `wrinkleproc check`
    proc = subprocess.run([sys.executable, "-m", "wrinkleproc", "check", str(customer)], capture_output=True,
                          text=True, cwd=REPO)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "[ready]" in proc.stdout

    # saved points are where the test clicked
    lm = json.loads((customer / "landmarks.json").read_text())
    for name in names:
        assert np.linalg.norm(np.subtract(lm["photo"][name], truth_lm["photo"][name])) < 1.0, name
    mesh = trimesh.load(customer / "scan.ply", force="mesh", process=False)
    cams = {v: Camera.from_json(server.annotator.scan_view(page.evaluate(f"window.wp.S.views.{v}.params"))["camera"])
            for v in ("front", "turned")}
    on_surface = trimesh.proximity.closest_point(mesh, np.array([lm["scan"][n] for n in names]))[1]
    assert on_surface.max() < 1e-6 * np.ptp(mesh.vertices, axis=0).max()
    for name in names:
        view, px = clicked[name]
        back = cams[view].project(np.array([lm["scan"][name]]))[0]
        assert np.linalg.norm(back - px) < 1.0, (name, back, px)
        # the truth point is on the visible surface: the click found it again
        assert np.linalg.norm(np.subtract(lm["scan"][name], truth_lm["scan"][name])) < 0.5, name
    st = {w["id"]: w for w in json.loads((customer / "strokes.json").read_text())["wrinkles"]}
    assert list(st) == ["w1", "w2", "w3", "forehead-s"]
    assert np.abs(np.subtract(st["w1"]["points"], poly)).max() < 1.0
    assert st["w1"]["region"] == "forehead" and st["w1"]["alpha"] == 0.4 and (st["w1"]["A"], st["w1"]["B"]) == (30, 70)
    assert (st["w2"]["A"], st["w2"]["B"]) == (0, 30)
    free = np.asarray(st["w2"]["points"], float)
    assert np.linalg.norm(free[0] - crow[0]) < 1.0 and np.linalg.norm(free[-1] - crow[-1]) < 1.0
    seg_d = _distance_to_polyline(free, crow)
    assert seg_d.max() < 1.5, seg_d.max()  # smoothing rounds the drawn corners by well under a wrinkle width
    assert st["w3"]["bulge"] == "right"
    assert st["forehead-s"]["source"] == "suggest" and "confidence" not in st["forehead-s"]
    assert st["forehead-s"]["points"] == truth_st["forehead-3"]["points"]


def _distance_to_polyline(points: np.ndarray, line: np.ndarray) -> np.ndarray:
    """(n,) distance of each point to the polyline ``line`` (m, 2)."""
    a, b = line[:-1], line[1:]
    ab = b - a
    t = np.clip(np.einsum("nmk,mk->nm", points[:, None, :] - a[None], ab) / np.einsum("mk,mk->m", ab, ab), 0, 1)
    proj = a[None] + t[..., None] * ab[None]
    return np.linalg.norm(points[:, None, :] - proj, axis=2).min(axis=1)


def test_page_shape_functions_match_python(browser, server):
    shape = pytest.importorskip("wrinkleproc.shape", reason="wrinkleproc.shape not built yet")
    page, errors = _page(browser, server.url)
    l = np.linspace(-4, 4, 161)
    cases = [(1.2, 0.4, 0.5, "both", "paper"), (0.8, 0.3, 0.25, "left", "paper"), (2.0, 0.6, 0.4, "right", "balanced"),
             (1.0, 0.5, 0.7, "both", "balanced")]
    for W, D, alpha, bulge, profile in cases:
        js = page.evaluate("([ls, W, D, a, b, p]) => ls.map((l) => window.wp.shape.crossSection(l, W, D, a, b, p))",
                           [l.tolist(), W, D, alpha, bulge, profile])
        py = shape.cross_section(l, W, D, alpha, bulge=bulge, profile=profile)
        assert np.abs(np.asarray(js) - py).max() < 1e-6 * D, (W, D, alpha, bulge, profile)
    lp = np.linspace(-0.5, 0.5, 201)
    for A, B in [(20, 80), (0, 30), (0, 0), (100, 100), (0, 100), (30, 70)]:
        js = page.evaluate("([ls, A, B]) => ls.map((x) => window.wp.shape.depthAttenuation(x, 1, 0.4, A, B))",
                           [lp.tolist(), A, B])
        assert np.abs(np.asarray(js) - shape.depth_attenuation(lp, 1.0, 0.4, A, B)).max() < 1e-12, (A, B)
    assert not errors


def test_unsaved_work_is_offered_back(browser, server, customer):
    truth = json.loads((SAMPLE / "landmarks.json").read_text())["photo"]
    context = browser.new_context(viewport={"width": 1500, "height": 1000}, bypass_csp=True)
    try:
        first = context.new_page()
        first.goto(server.url)
        first.wait_for_selector("body[data-loaded='1']", timeout=60000)
        for name in ("exocanthion_r", "exocanthion_l"):
            _click_image(first, "photo", *truth[name])
        first.wait_for_timeout(600)  # the draft is stored 300 ms after the last change
        second = context.new_page()  # same browser profile, e.g. after the first tab was closed
        second.goto(server.url)
        second.wait_for_selector("body[data-loaded='1']", timeout=60000)
        assert "Unsaved work" in second.locator("#messages").inner_text()
        second.click("#messages button:text('restore it')")
        got = second.evaluate("window.wp.S.lm.photo")
        assert set(got) == {"exocanthion_r", "exocanthion_l"}
        assert second.locator("#next-photo").inner_text() == "endocanthion_r"
        assert not (customer / "landmarks.json").exists()  # a draft is not a save
    finally:
        context.close()
