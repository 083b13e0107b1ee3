"""The annotation page in headless Chromium (Debian's /usr/bin/chromium) via Playwright, as an
operator uses it (issue 18).

One browser and one server for the module, on a copy of the sample customer that processes
to ``ok`` (bruno-turned) without landmarks, strokes or READY; each test starts from that
folder again (its own files put back) in a fresh browser context (no draft left by another
test).  The server renders each scan view once, so every page after the first loads in
about a second.

- the shortest way from photo + scan to READY (Place automatically, Suggest, Accept all,
  Mark ready), its clicks counted; ``wrinkleproc check`` accepts the folder; the slow test
  processes it to ``ok``;
- undo / redo, the shortcut list, the smaller items (status of a fresh folder, preset menu,
  the next landmark after removals), photo clicks within 1 px when zoomed;
- a scan view turned by dragging (yaw and pitch), a click places; two clicks started 3 ms
  apart, before the server answers the first, go to two landmarks; readable labels that do
  not overlap;
- the live alignment check: a landmark dragged onto the other eye is marked, Save warns,
  Mark ready refuses with the reason;
- the print preview in the stroke form, an edited id keeps its label, suggestions accepted,
  edited and dismissed;
- freehand and preset strokes saved; Preview (slow: the nightly alignment and projection);
- the page's shape functions against wrinkleproc.shape; unsaved work offered back.

Screenshots go to test-artifacts/ (annotate-*.png).
"""

from __future__ import annotations

import json
import re
import shutil
import subprocess
import sys
import threading
from pathlib import Path

import numpy as np
import pytest
import yaml

from tests.helpers import need_tool
from wrinkleproc.config import load_printers
from wrinkleproc.camera import Camera
from wrinkleproc.config import load_config

REPO = Path(__file__).resolve().parents[1]
SAMPLE = REPO / "samples" / "queue" / "bruno-turned"
ARTIFACTS = REPO / "test-artifacts"
ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
        "--disable-background-networking", "--disable-component-update", "--disable-sync"]
MADE = ("landmarks.json", "strokes.json", "READY", "strokes.suggested.json", ".backup", ".preview")
PRINTERS = load_printers()
TRUTH_LM = json.loads((SAMPLE / "landmarks.json").read_text())
TRUTH_ST = {w["id"]: w for w in json.loads((SAMPLE / "strokes.json").read_text())["wrinkles"]}

pytestmark = [pytest.mark.slow, pytest.mark.debian]  # a browser session: tens of seconds


@pytest.fixture(scope="module")
def browser():
    exe = need_tool("chromium")  # Debian's /usr/bin/chromium
    sync_api = pytest.importorskip("playwright.sync_api", reason="needs the playwright package (pip install playwright)")
    with sync_api.sync_playwright() as p:
        b = p.chromium.launch(executable_path=exe, args=ARGS)
        yield b
        b.close()


@pytest.fixture(scope="module")
def folder(tmp_path_factory):
    dest = tmp_path_factory.mktemp("annotate") / "bruno-turned"
    shutil.copytree(SAMPLE, dest)
    return dest


@pytest.fixture(scope="module")
def server(folder):
    from wrinkleproc.annotate import serve

    config = load_config()
    # smaller renders (the canvas is 320 x 400 anyway) and a shorter delay before the live checks: a faster test
    config["annotate"] = dict(config["annotate"], view_width=360, view_height=450, check_delay_ms=60)
    srv = serve(folder, 0, config)
    t = threading.Thread(target=srv.serve_forever, daemon=True)
    t.start()
    yield srv
    srv.shutdown()
    srv.server_close()


def _reset(folder: Path, **files) -> None:
    """The folder as the operator gets it: photo, scan, order.yaml, plus ``files``."""
    for name in MADE:
        p = folder / name
        if p.is_dir():
            shutil.rmtree(p)
        elif p.exists():
            p.unlink()
    for name, doc in files.items():
        (folder / name.replace("_", ".")).write_text(json.dumps(doc))


class Operator:
    """A page in a fresh browser context, and the operator's clicks on it, counted."""

    def __init__(self, browser, url):
        self.context = browser.new_context(viewport={"width": 1500, "height": 1000}, bypass_csp=True)
        # bypass_csp: Playwright evaluates its wait predicates with eval, which the page's CSP forbids
        self.page = self.context.new_page()
        self.errors: list[str] = []
        self.page.on("pageerror", lambda e: self.errors.append(str(e)))
        self.clicks = 0
        self.page.goto(url)
        self.page.wait_for_selector("body[data-loaded='1']", timeout=120000)

    def click(self, selector: str) -> None:
        self.clicks += 1
        self.page.click(selector)

    def click_image(self, view: str, x: float, y: float) -> dict:
        pos = self.screen(view, x, y)
        box = self.page.locator(CANVAS[view]).bounding_box()
        assert box["x"] < pos["x"] < box["x"] + box["width"] and box["y"] < pos["y"] < box["y"] + box["height"], \
            f"{view} point ({x}, {y}) is off the visible canvas"
        self.clicks += 1
        self.page.mouse.click(pos["x"], pos["y"])
        return pos

    def drag(self, a: dict, b: dict, steps: int = 6) -> None:
        self.page.mouse.move(a["x"], a["y"])
        self.page.mouse.down()
        self.page.mouse.move(b["x"], b["y"], steps=steps)
        self.page.mouse.up()

    def screen(self, view: str, x: float, y: float) -> dict:
        return self.page.evaluate("([v, x, y]) => window.wp.screenOf(v, x, y)", [view, x, y])

    def js(self, expr: str, arg=None):
        return self.page.evaluate(expr, arg)

    def idle(self) -> None:
        self.page.wait_for_function("window.wp.busy() === 0", timeout=120000)

    def text(self, selector: str) -> str:
        return self.page.locator(selector).inner_text()

    def shot(self, name: str) -> None:
        ARTIFACTS.mkdir(exist_ok=True)
        self.page.screenshot(path=str(ARTIFACTS / f"annotate-{name}.png"))

    def close(self) -> None:
        self.context.close()


CANVAS = {"photo": "#photo", "front": "#scan-front-view", "turned": "#scan-turned-view"}


@pytest.fixture()
def operator(browser, server, folder):
    _reset(folder)
    ops = []

    def open_page(**files):
        _reset(folder, **files)
        op = Operator(browser, server.url)
        ops.append(op)
        return op

    yield open_page
    for op in ops:
        errors = op.errors
        op.close()
        assert not errors, errors


def _boxes_apart(labels: list[dict], width: float, height: float) -> None:
    for i, a in enumerate(labels):
        assert a["x"] >= 0 and a["y"] >= 0 and a["x"] + a["w"] <= width and a["y"] + a["h"] <= height, a
        for b in labels[i + 1:]:
            ox = min(a["x"] + a["w"], b["x"] + b["w"]) - max(a["x"], b["x"])
            oy = min(a["y"] + a["h"], b["y"] + b["h"]) - max(a["y"], b["y"])
            assert ox <= 0.5 or oy <= 0.5, (a["name"], b["name"])


# ----------------------------------------------------------------------------- photo + scan -> READY


def _models():
    facemesh = pytest.importorskip("wrinkleproc.facemesh")
    try:
        facemesh.ensure_models()
    except facemesh.ModelUnavailable as exc:
        pytest.skip(f"needs the face landmark model: {exc.problems[0].message}")


@pytest.fixture(scope="module")
def shortest_session(browser, server, folder, tmp_path_factory):
    """The shortest way an operator takes from photo + scan to READY, clicks counted; the
    READY folder is kept (a copy) for the processing test."""
    _models()
    _reset(folder)
    op = Operator(browser, server.url)
    try:
        op.click("#btn-auto")
        op.idle()
        placed = op.js("window.wp.S.lm")
        auto_msg = op.text("#messages")
        op.shot("auto")
        labels = {v: op.js("(v) => window.wp.labels(v)", v) for v in ("photo", "front", "turned")}
        sizes = {v: op.js("(s) => { const c = document.querySelector(s); return [c.width, c.height]; }", CANVAS[v])
                 for v in labels}
        check = op.js("window.wp.S.check")
        op.click("nav.tabs button[data-mode=strokes]")
        op.click("#btn-suggest")
        op.idle()
        suggested = op.js("window.wp.S.suggested.map((s) => s.w.id)")
        on_scan = op.js("window.wp.S.check.suggested")  # the open suggestions' projection (live check)
        op.click("#btn-accept-all")
        op.idle()
        strokes = op.js("window.wp.S.strokes")
        accept_msg = op.text("#messages")
        op.shot("suggested")
        op.click("#btn-ready")
        op.idle()
        messages = op.text("#messages")
        op.shot("ready")
        errors = list(op.errors)
    finally:
        op.close()
    kept = tmp_path_factory.mktemp("ready") / folder.name
    shutil.copytree(folder, kept)
    return {"clicks": op.clicks, "placed": placed, "auto_msg": auto_msg, "labels": labels, "sizes": sizes,
            "check": check, "suggested": suggested, "strokes": strokes, "on_scan": on_scan, "accept_msg": accept_msg,
            "messages": messages,
            "errors": errors, "folder": kept}


def test_photo_and_scan_to_ready_in_five_clicks(shortest_session):
    s = shortest_session
    assert not s["errors"], s["errors"]
    assert s["clicks"] <= 15 and s["clicks"] == 5  # auto, Wrinkles tab, Suggest, Accept all, Mark ready
    names = set(TRUTH_LM["photo"]) - {"glabella", "nasion"}
    assert names <= set(s["placed"]["photo"]) and names <= set(s["placed"]["scan"])
    assert "automatically" in s["auto_msg"]
    assert s["check"]["ran"] and s["check"]["ok"] and not s["check"]["off"]  # the live check agrees with them
    # labels do not overlap each other nor leave their canvas
    for v, labels in s["labels"].items():
        assert len(labels) >= 8, v  # a turned view hides some of the far side's landmarks
        _boxes_apart(labels, *s["sizes"][v])
    # every suggestion wholly on the scan became a stroke; the ones off it or clipped did not (said by name)
    kept = [sid for sid, on in zip(s["suggested"], s["on_scan"]) if on["status"] == "ok"]
    assert [st["id"] for st in s["strokes"]] == kept and len(kept) >= 3
    assert all(st["source"] == "suggest" and "confidence" not in st for st in s["strokes"])
    left = [sid for sid in s["suggested"] if sid not in kept]
    if left:  # said at Accept all, by name
        assert "Not accepted: " in s["accept_msg"] and all(sid in s["accept_msg"] for sid in left)
    assert "READY written" in s["messages"]
    proc = subprocess.run([sys.executable, "-m", "wrinkleproc", "check", str(s["folder"])], capture_output=True,
                          text=True, cwd=REPO)
    assert proc.returncode == 0 and "[ready]" in proc.stdout, proc.stdout + proc.stderr


@pytest.mark.slow
def test_the_ready_folder_processes_and_warns_only_for_too_fine_suggestions(shortest_session, tmp_path):
    """The folder the page wrote processes (exit 0, every accepted stroke carved). Its only possible warning
    is the printer's: a suggested wrinkle too fine to show at this size even at the relief cap, named with the
    size at which it would show (the suggestions estimate depth and width; they are not filtered by printer)."""
    out, cfg = tmp_path / "out", tmp_path / "config.yaml"
    cfg.write_text("suggest:\n  in_report: false\n")  # the report's suggestions: advice only, never the status
    proc = subprocess.run([sys.executable, "-m", "wrinkleproc", "process", str(shortest_session["folder"]),
                           "--out", str(out), "--no-report", "--config", str(cfg)], capture_output=True, text=True,
                          cwd=REPO, timeout=900)
    summary = json.loads((out / "summary.json").read_text())
    why = (proc.stdout + proc.stderr, summary.get("reasons"), summary.get("warnings"))
    assert proc.returncode == 0 and summary["status"] in ("ok", "warn") and not summary["warnings"], why
    ids = {st["id"] for st in shortest_session["strokes"]}
    for reason in summary["reasons"]:  # warn: only wrinkles that will not show, all of them suggestions, with a size
        m = re.fullmatch(r"\d+ wrinkle\(s\) will not show at this print size on \w+: ([\w, -]+); they would show at "
                         r"\d+ mm tall or choose a finer printer\.", reason)
        assert m and set(m.group(1).split(", ")) <= ids, why
    assert len(summary["wrinkles"]) == len(shortest_session["strokes"])


# ----------------------------------------------------------------------------- undo, shortcuts, small items


def test_undo_redo_shortcuts_and_the_next_landmark(operator, folder):
    op = operator()
    names = op.js("window.wp.S.info.names")
    assert op.text("#status") == "nothing saved yet"  # not "saved · not ready" before anything is saved
    keys = op.text("#keys")
    assert "Ctrl+Z" in keys and "Ctrl+Shift+Z" in keys and "drag (scan)" in keys
    # the new-stroke preset menu is there before the first stroke
    assert set(op.js("[...document.querySelectorAll('#new-preset option')].map((o) => o.value)")) >= {
        "forehead", "crows_feet", "nasolabial"}
    # zoomed in: clicks still land within 1 px
    box = op.page.locator("#photo").bounding_box()
    op.page.mouse.move(box["x"] + box["width"] * 0.45, box["y"] + box["height"] * 0.5)
    op.page.mouse.wheel(0, -100)
    op.page.wait_for_timeout(50)
    for name in names[:5]:
        assert op.text("#next-photo") == name
        op.click_image("photo", *TRUTH_LM["photo"][name])
    got = op.js("window.wp.S.lm.photo")
    assert list(got) == names[:5]
    assert max(np.linalg.norm(np.subtract(got[n], TRUTH_LM["photo"][n])) for n in got) < 1.0
    op.page.keyboard.press("Control+z")
    op.page.keyboard.press("Control+z")
    assert list(op.js("window.wp.S.lm.photo")) == names[:3] and op.text("#next-photo") == names[3]
    op.page.keyboard.press("Control+Shift+z")
    assert list(op.js("window.wp.S.lm.photo")) == names[:4]
    # an early save is refused (too few landmarks): said in the page, nothing written
    op.click("#btn-save")
    op.idle()
    assert op.page.locator("#messages .msg.error").count() >= 1 and "at least" in op.text("#messages")
    assert not (folder / "landmarks.json").exists()
    # a drag is one undo step
    a = op.screen("photo", *TRUTH_LM["photo"][names[0]])
    op.drag(a, {"x": a["x"] + 30, "y": a["y"] + 20})
    assert np.linalg.norm(np.subtract(op.js("window.wp.S.lm.photo")[names[0]], TRUTH_LM["photo"][names[0]])) > 20
    op.page.keyboard.press("Control+z")
    assert op.js("window.wp.S.lm.photo")[names[0]] == got[names[0]]
    # two removals (the 2nd, then the 4th): the next is the first missing in the guided order
    for name in (names[1], names[3]):
        op.click_image("photo", *TRUTH_LM["photo"][name])  # selects it
        op.page.keyboard.press("Delete")
    assert op.text("#next-photo") == names[1]
    op.page.keyboard.press("Control+z")
    op.page.keyboard.press("Control+z")
    assert list(op.js("window.wp.S.lm.photo")) == names[:4]
    assert op.text("#status") == "not saved yet" and not op.page.locator("#btn-undo").is_disabled()
    # a stroke: drawn, its depth edited, deleted; every step undone
    op.click("nav.tabs button[data-mode=strokes]")
    for p in TRUTH_ST["forehead-2"]["points"][::7]:
        op.click_image("photo", *p)
    op.page.keyboard.press("Enter")
    assert op.js("window.wp.S.strokes.length") == 1
    before = op.js("window.wp.S.strokes[0].depth_mm")
    op.page.fill("#f-depth_mm", "0.9")
    assert op.js("window.wp.S.strokes[0].depth_mm") == 0.9
    op.page.keyboard.press("Control+z")  # in the field too, Ctrl+Z is the page's undo
    assert op.js("window.wp.S.strokes[0].depth_mm") == before
    assert float(op.page.input_value("#f-depth_mm")) == before
    op.click("#btn-delete-stroke")
    assert op.js("window.wp.S.strokes.length") == 0
    op.page.keyboard.press("Control+z")
    assert op.js("window.wp.S.strokes.length") == 1
    op.page.keyboard.press("Control+z")
    assert op.js("window.wp.S.strokes.length") == 0
    op.page.keyboard.press("Control+y")
    assert op.js("window.wp.S.strokes.length") == 1
    op.shot("undo")


# ----------------------------------------------------------------------------- scan views


def test_scan_view_turns_by_dragging_and_quick_clicks_are_not_lost(operator, server):
    op = operator()
    names = op.js("window.wp.S.info.names")
    k = op.js("window.wp.S.info.views.drag_deg_per_px")
    box = op.page.locator(CANVAS["front"]).bounding_box()
    c = {"x": box["x"] + box["width"] / 2, "y": box["y"] + box["height"] / 2}
    op.drag(c, {"x": c["x"] + 40, "y": c["y"] - 30}, steps=8)
    assert op.js("window.wp.S.want.front") == {"yaw": pytest.approx(-40 * k), "pitch": pytest.approx(-30 * k)}
    op.idle()
    assert op.js("window.wp.S.lm.scan") == {} and "No scan surface" not in op.text("#messages")
    params = op.js("window.wp.S.views.front.params")
    assert (params["yaw"], params["pitch"]) == (pytest.approx(-40 * k), pytest.approx(-30 * k))  # rendered there
    assert f"pitch {-30 * k:.0f}°" in op.text("#angles-front")
    # two clicks 10 ms apart, before the server has answered the first: each goes to its own landmark
    targets = []
    for name in names[:2]:
        X = TRUTH_LM["scan"][name]
        assert not op.js("([v, X]) => window.wp.hidden(v, X)", ["front", X]), name
        targets.append(op.js("([v, X]) => window.wp.project(v, X)", ["front", X]))
    screens = [op.screen("front", *px) for px in targets]
    stamps = op.js("""(pts) => new Promise((done) => {
        const c = document.querySelector('#scan-front-view'), t = [];
        const fire = (type, p) => c.dispatchEvent(new PointerEvent(type, {clientX: p.x, clientY: p.y, button: 0,
            buttons: type === 'pointerdown' ? 1 : 0, bubbles: true, pointerId: 1, isPrimary: true}));
        t.push(performance.now()); fire('pointerdown', pts[0]); fire('pointerup', pts[0]);
        while (performance.now() - t[0] < 3) { /* 3 ms */ }
        t.push(performance.now()); fire('pointerdown', pts[1]); fire('pointerup', pts[1]);
        done([t, Object.keys(window.wp.S.pending)]);
    })""", screens)
    (t0, t1), pending = stamps
    # the second click starts 3 ms after the first (a few more if this shared machine preempts the
    # browser: not a timed assertion); both wait for the server: nothing was answered in between
    assert t1 - t0 >= 3 and pending == names[:2], (t1 - t0, pending)
    print(f"two scan clicks {t1 - t0:.1f} ms apart")
    op.page.wait_for_function("(n) => document.querySelector('#next-scan').textContent === n", arg=names[2])
    op.idle()
    got = op.js("window.wp.S.lm.scan")
    assert list(got) == names[:2]
    cam = Camera.from_json(server.annotator.scan_view(params)["camera"])
    for name, px in zip(names[:2], targets):
        assert np.linalg.norm(cam.project(np.array([got[name]]))[0] - px) < 1.0, name
        assert np.linalg.norm(np.subtract(got[name], TRUTH_LM["scan"][name])) < 1.0, name
    # a plain click places the next one; a drag that starts on a landmark moves it (no turn)
    X = TRUTH_LM["scan"][names[2]]
    op.click_image("front", *op.js("([v, X]) => window.wp.project(v, X)", ["front", X]))
    op.idle()
    assert names[2] in op.js("window.wp.S.lm.scan")
    op.shot("turned-view")


# ----------------------------------------------------------------------------- live checks


def test_a_landmark_dragged_onto_the_other_eye_is_marked_and_blocks_ready(operator, folder):
    op = operator(landmarks_json=TRUTH_LM, strokes_json={"wrinkles": list(TRUTH_ST.values())})
    op.idle()
    assert "good" in op.page.locator("#check-summary").get_attribute("class")
    a = op.screen("photo", *TRUTH_LM["photo"]["exocanthion_r"])
    b = op.screen("photo", TRUTH_LM["photo"]["exocanthion_l"][0] - 12, TRUTH_LM["photo"]["exocanthion_l"][1] + 6)
    op.drag(a, b)
    moved = np.linalg.norm(np.subtract(op.js("window.wp.S.lm.photo.exocanthion_r"), TRUTH_LM["photo"]["exocanthion_r"]))
    assert moved > 250
    op.idle()
    summary = op.text("#check-summary")
    assert "Off: exocanthion_r" in summary and "Mark ready refuses" in summary
    assert "bad" in op.page.locator("#lm-table tr[data-name=exocanthion_r]").get_attribute("class")
    assert op.page.locator("#lm-table tr.bad").count() == 1  # only the one that was moved
    pct = float(op.page.locator("#lm-table tr[data-name=exocanthion_r] td.off").inner_text())
    assert 80 < pct < 120  # about one eye distance, against the fit of the other landmarks
    assert "exocanthion_r" in [lab["name"] for lab in op.js("window.wp.labels('photo')")]
    op.shot("landmark-off")
    op.click("#btn-save")
    op.idle()
    msgs = op.text("#messages")
    assert "Saved" in msgs and "nightly run will reject" in msgs and "exocanthion_r" in msgs
    assert op.page.locator("#messages .msg.warning").count() >= 1
    assert json.loads((folder / "landmarks.json").read_text())["photo"]["exocanthion_r"] != TRUTH_LM["photo"]["exocanthion_r"]
    op.click("#btn-ready")
    op.idle()
    msgs = op.text("#messages")
    assert "Not marked ready" in msgs and "exocanthion_r" in msgs and not (folder / "READY").exists()
    # undone, the same folder is accepted
    op.page.keyboard.press("Control+z")
    op.idle()
    assert "good" in op.page.locator("#check-summary").get_attribute("class")
    op.click("#btn-ready")
    op.idle()
    assert "READY written" in op.text("#messages") and (folder / "READY").is_file()


def test_print_preview_in_the_stroke_form_and_suggestions(operator):
    truth = list(TRUTH_ST.values())
    sugg = [dict(truth[i], id=f"s{i}", confidence=0.9 - 0.1 * i) for i in (0, 1, 2)]
    op = operator(landmarks_json=TRUTH_LM, strokes_suggested_json={"wrinkles": sugg})
    op.click("nav.tabs button[data-mode=strokes]")
    op.page.select_option("#new-preset", "forehead")
    for p in TRUTH_ST["forehead-3"]["points"][::5]:
        op.click_image("photo", *p)
    op.page.keyboard.press("Enter")
    op.idle()
    target = op.js("window.wp.S.print.target")
    order = yaml.safe_load((SAMPLE / "order.yaml").read_text())
    assert target["printer"] == order["printer"] and target["ordered"] == f"{order['height_mm']:g} mm tall"
    pr = op.js("window.wp.S.print.strokes[0]")
    form = op.text("#f-print")
    assert PRINTERS[order["printer"]]["label"] in form and f"depth {pr['printed_depth_mm']:.2f} mm" in form
    assert pr["shows"] and "It will show" in form
    # too shallow for the printer even after the capped gain: said in the form and the list
    op.page.fill("#f-depth_mm", "0.02")
    op.idle()
    pr = op.js("window.wp.S.print.strokes[0]")
    assert not pr["shows"] and pr["printed_depth_mm"] < target["min_depth_mm"]
    form = op.text("#f-print")
    assert "will NOT show" in form and f"{pr['shows_at_height_mm']:.0f} mm tall" in form
    assert "✗ will not show" in op.text("#stroke-list")
    op.shot("print-preview")
    # an edited id keeps the stroke's label in the list
    op.page.fill("#f-id", "brow")
    item = op.page.locator("#stroke-list li").nth(0).inner_text()
    assert item.startswith("brow") and "forehead line" in item
    # suggestions: accept, edit (accepted, select tool to move its points), dismiss
    assert op.page.locator("#suggested-list li").count() == 3
    op.click("#suggested-list button[data-accept='0']")
    op.click("#suggested-list button[data-edit='1']")
    assert op.js("window.wp.S.tool") == "select" and op.js("window.wp.S.selStroke") == 2
    p = op.js("window.wp.S.strokes[2].points[3]")
    op.drag(op.screen("photo", *p), op.screen("photo", p[0] + 6, p[1] - 8))
    assert np.linalg.norm(np.subtract(op.js("window.wp.S.strokes[2].points[3]"), p)) > 5
    op.click("#suggested-list button[data-reject='2']")
    st = op.js("window.wp.S.strokes")
    assert [s["id"] for s in st] == ["brow", "s0", "s1"] and all(s["source"] == "suggest" for s in st[1:])
    assert "all suggestions handled" in op.text("#suggested-list")
    op.page.keyboard.press("Control+z")  # the dismissal
    assert op.page.locator("#suggested-list li").count() == 1


def _distance_to_polyline(points: np.ndarray, line: np.ndarray) -> np.ndarray:
    """(n,) distance of each point to the polyline ``line`` (m, 2)."""
    a, b = line[:-1], line[1:]
    ab = b - a
    t = np.clip(np.einsum("nmk,mk->nm", points[:, None, :] - a[None], ab) / np.einsum("mk,mk->m", ab, ab), 0, 1)
    proj = a[None] + t[..., None] * ab[None]
    return np.linalg.norm(points[:, None, :] - proj, axis=2).min(axis=1)


def test_freehand_and_preset_strokes_are_saved(operator, folder):
    op = operator(landmarks_json=TRUTH_LM)
    op.click("nav.tabs button[data-mode=strokes]")
    # a freehand crow's foot: smoothed and simplified, within 1.5 px of the drawn line
    op.page.check("input[name=tool][value=freehand]")
    crow = np.asarray(TRUTH_ST["crowsfeet-l-1"]["points"], float)
    dense = np.concatenate([np.linspace(crow[i], crow[i + 1], 3, endpoint=False) for i in range(len(crow) - 1)]
                           + [crow[-1:]])
    trace = op.js("(pts) => pts.map(([x, y]) => window.wp.screenOf('photo', x, y))", dense.tolist())
    op.page.mouse.move(trace[0]["x"], trace[0]["y"])
    op.page.mouse.down()
    for s in trace[1:]:
        op.page.mouse.move(s["x"], s["y"])
    op.page.mouse.up()
    op.page.select_option("#f-preset", "crows_feet")
    # a nasolabial fold with its preset: the bulge goes to the cheek side
    op.page.check("input[name=tool][value=polyline]")
    naso = TRUTH_ST["nasolabial-l"]["points"][::4] + [TRUTH_ST["nasolabial-l"]["points"][-1]]
    for p in naso:
        op.click_image("photo", *p)
    op.click("#btn-finish")
    op.page.select_option("#f-preset", "nasolabial")
    assert op.js("window.wp.S.strokes[1].bulge") == TRUTH_ST["nasolabial-l"]["bulge"]
    op.click("#btn-save")
    op.idle()
    assert op.page.locator("#messages .msg.error").count() == 0, op.text("#messages")
    st = json.loads((folder / "strokes.json").read_text())["wrinkles"]
    assert [w["region"] for w in st] == ["crows_feet", "nasolabial"] and (st[0]["A"], st[0]["B"]) == (0, 30)
    free = np.asarray(st[0]["points"], float)
    assert np.linalg.norm(free[0] - crow[0]) < 1.0 and np.linalg.norm(free[-1] - crow[-1]) < 1.0
    assert _distance_to_polyline(free, crow).max() < 1.5  # smoothing rounds corners by well under a wrinkle width


@pytest.mark.slow
def test_preview_shows_the_nightly_alignment_and_projection(operator):
    op = operator(landmarks_json=TRUTH_LM, strokes_json={"wrinkles": [TRUTH_ST["crowsfeet-l-1"], TRUTH_ST["nasolabial-l"]]})
    op.click("#btn-preview")
    op.idle()
    op.page.wait_for_function("document.querySelectorAll('#residuals tbody tr').length > 0", timeout=60000)
    # the operator's landmarks, and the automatic ones where the operator placed none (alare_r is hidden)
    rows = op.page.locator("#residuals tbody tr").all_inner_texts()
    assert len(rows) >= len(TRUTH_LM["photo"]), rows
    assert all(any(n in r for r in rows) for n in TRUTH_LM["photo"]), rows
    assert "2 wrinkle(s) projected" in op.text("#messages")
    op.shot("preview")


# ----------------------------------------------------------------------------- older checks


def test_page_shape_functions_match_python(operator):
    shape = pytest.importorskip("wrinkleproc.shape", reason="wrinkleproc.shape not built yet")
    op = operator()
    l = np.linspace(-4, 4, 161)
    cases = [(1.2, 0.4, 0.5, "both", "paper"), (0.8, 0.3, 0.25, "left", "paper"), (2.0, 0.6, 0.4, "right", "balanced"),
             (1.0, 0.5, 0.7, "both", "balanced")]
    for W, D, alpha, bulge, profile in cases:
        js = op.js("([ls, W, D, a, b, p]) => ls.map((l) => window.wp.shape.crossSection(l, W, D, a, b, p))",
                   [l.tolist(), W, D, alpha, bulge, profile])
        py = shape.cross_section(l, W, D, alpha, bulge=bulge, profile=profile)
        assert np.abs(np.asarray(js) - py).max() < 1e-6 * D, (W, D, alpha, bulge, profile)
    lp = np.linspace(-0.5, 0.5, 201)
    for A, B in [(20, 80), (0, 30), (0, 0), (100, 100), (0, 100), (30, 70)]:
        js = op.js("([ls, A, B]) => ls.map((x) => window.wp.shape.depthAttenuation(x, 1, 0.4, A, B))",
                   [lp.tolist(), A, B])
        assert np.abs(np.asarray(js) - shape.depth_attenuation(lp, 1.0, 0.4, A, B)).max() < 1e-12, (A, B)


def test_unsaved_work_is_offered_back(operator, browser, server, folder):
    first = operator()
    for name in ("exocanthion_r", "exocanthion_l"):
        first.click_image("photo", *TRUTH_LM["photo"][name])
    first.page.wait_for_timeout(600)  # the draft is stored 300 ms after the last change
    second = first.context.new_page()  # same browser profile, e.g. after the first tab was closed
    second.goto(server.url)
    second.wait_for_selector("body[data-loaded='1']", timeout=60000)
    assert "Unsaved work" in second.locator("#messages").inner_text()
    second.click("#messages button:text('restore it')")
    assert set(second.evaluate("window.wp.S.lm.photo")) == {"exocanthion_r", "exocanthion_l"}
    assert second.locator("#next-photo").inner_text() == "endocanthion_r"
    assert not (folder / "landmarks.json").exists()  # a draft is not a save
