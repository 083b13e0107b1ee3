"""Property tests over the operator-edited files: landmarks.json, strokes.json, order.yaml.

Whatever a generated file holds (valid-looking, nearly valid, garbage bytes, absurd numbers),
``check_folder`` either accepts the folder or rejects it with operator-facing problems
(customer, file, what is wrong, fix) — never a traceback, never a hang — and never changes a
byte of the folder.  ``load_customer`` agrees: a Customer or an InputError, nothing else.
"""

from __future__ import annotations

import json
import math
import shutil
import signal
from contextlib import contextmanager
from pathlib import Path

import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from tests.helpers import snapshot
from wrinkleproc.config import load_config
from wrinkleproc.errors import InputError
from wrinkleproc.landmarks import NAMES
from wrinkleproc.synthetic import HeadParams, head_mesh
from wrinkleproc.validate import Customer, check_folder, load_customer

REPO = Path(__file__).resolve().parents[1]
SAMPLE = REPO / "samples" / "queue" / "alice-frontal"
CID = "prop-01"
HANG_S = 20  # one check taking this long is a hang (a check takes ~0.05 s)

SETTINGS = settings(deadline=None, max_examples=60, suppress_health_check=[HealthCheck.function_scoped_fixture,
                                                                          HealthCheck.too_slow])


@pytest.fixture(scope="module")
def base(tmp_path_factory) -> Path:
    """A valid folder (sample photo, landmarks, strokes, order; a low-resolution scan of the same head), no READY
    manifest (an empty READY), so a changed file is judged on its content, not on a checksum."""
    f = tmp_path_factory.mktemp("prop") / CID
    f.mkdir()
    for name in ("photo.jpg", "landmarks.json", "strokes.json", "order.yaml"):
        shutil.copyfile(SAMPLE / name, f / name)
    head_mesh(HeadParams(n_theta=64, n_face_rows=48, n_dome_rows=16)).export(f / "scan.ply", encoding="binary")
    (f / "READY").write_text("")
    assert check_folder(f).valid, [p.line() for p in check_folder(f).problems]
    return f


@pytest.fixture(scope="module")
def config():
    return load_config()


@contextmanager
def no_hang(seconds: int = HANG_S):
    def boom(signum, frame):
        raise TimeoutError(f"check_folder did not return within {seconds} s (a hang)")

    old = signal.signal(signal.SIGALRM, boom)
    signal.alarm(seconds)
    try:
        yield
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, old)


def judge(folder: Path, config: dict, file: str) -> None:
    """The property: accepted, or rejected with operator-facing problems; folder untouched; load agrees."""
    before = snapshot(folder)
    with no_hang():
        r = check_folder(folder, config)
    assert snapshot(folder) == before, "check_folder changed the customer's files"
    errors = [p for p in r.problems if p.severity == "error"]
    assert r.valid == (not errors)
    for p in r.problems:
        assert p.customer == CID
        assert p.message.strip() and p.fix.strip() and p.code
        assert p.code != "internal-error"
        assert "Traceback" not in p.message
        assert len(p.message) < 4000, p.message[:300]  # a line an operator reads, not a dump
        line = p.line()
        assert line.startswith(f"{'' if p.severity == 'error' else '[' + p.severity + '] '}{CID}")
    if not r.valid:
        # the problem is blamed on the file that was changed (or the order/scale it implies), not on an
        # untouched file
        assert {p.file for p in errors} <= {file, "order.yaml", "landmarks.json"}, [p.line() for p in errors]
    with no_hang():
        try:
            c = load_customer(folder, config, keep_mesh=False)
        except InputError as exc:
            assert not r.valid
            assert exc.problems and all(p.severity == "error" for p in exc.problems)
        else:
            assert r.valid and isinstance(c, Customer)
    assert snapshot(folder) == before


# --------------------------------------------------------------------------- strategies

finite = st.floats(allow_nan=False, allow_infinity=False)
absurd = st.sampled_from([0, -1, -0.0, 1e308, -1e308, 1.7976931348623157e308, 5e-324, 10 ** 30, -(10 ** 30),
                          10 ** 400, 2 ** 63, True, False])
number = st.one_of(finite, absurd, st.integers(), st.floats(0, 2000))
coord = st.one_of(number, st.none(), st.text(max_size=5), st.booleans())
json_leaf = st.one_of(st.none(), st.booleans(), st.integers(), finite, absurd, st.text(max_size=20))
any_json = st.recursive(json_leaf, lambda c: st.lists(c, max_size=5) | st.dictionaries(st.text(max_size=10), c,
                                                                                        max_size=5), max_leaves=25)
name = st.one_of(st.sampled_from(NAMES), st.text(min_size=0, max_size=12),
                 st.sampled_from(["exocanthion_r", "exocanthion_l", "a b", "é", "__proto__", "x" * 80]))


def point(dim: int):
    return st.one_of(st.lists(coord, min_size=dim, max_size=dim), st.lists(coord, max_size=5),
                     st.lists(st.floats(-100, 1300), min_size=dim, max_size=dim), any_json)


def text_mutation(original: str):
    """Truncate, splice or corrupt the valid file's text."""
    n = len(original)
    return st.one_of(
        st.integers(0, n).map(lambda i: original[:i]),
        st.tuples(st.integers(0, n), st.text(max_size=8)).map(lambda t: original[:t[0]] + t[1] + original[t[0]:]),
        st.tuples(st.integers(0, n), st.integers(0, 40)).map(lambda t: original[:t[0]] + original[t[0] + t[1]:]),
    )


def dumps(obj) -> str:
    return json.dumps(obj, allow_nan=True)


# --------------------------------------------------------------------------- landmarks.json


@SETTINGS
@given(data=st.data())
def test_landmarks_structured(base, config, data):
    orig = json.loads((SAMPLE / "landmarks.json").read_text())
    lm = {"photo": dict(orig["photo"]), "scan": dict(orig["scan"])}
    for _ in range(data.draw(st.integers(1, 4), label="edits")):
        half = data.draw(st.sampled_from(["photo", "scan"]))
        action = data.draw(st.sampled_from(["set", "drop", "add", "scale"]))
        key = data.draw(st.sampled_from(sorted(lm[half])) if lm[half] and action != "add" else name)
        if action == "drop":
            lm[half].pop(key, None)
        elif action == "scale":
            k = data.draw(number)
            try:
                lm[half] = {n: [float(c) * k for c in v] for n, v in lm[half].items()}
            except (TypeError, ValueError, OverflowError):
                pass
        else:
            lm[half][key] = data.draw(point(2 if half == "photo" else 3))
    if data.draw(st.booleans()):
        lm[data.draw(st.sampled_from(["photo", "scan", "extra"]))] = data.draw(any_json)
    (base / "landmarks.json").write_text(dumps(lm))
    try:
        judge(base, config, "landmarks.json")
    finally:
        shutil.copyfile(SAMPLE / "landmarks.json", base / "landmarks.json")


@SETTINGS
@given(content=st.one_of(any_json.map(dumps), st.binary(max_size=200).map(lambda b: b.decode("latin-1")),
                         text_mutation((SAMPLE / "landmarks.json").read_text())))
def test_landmarks_raw(base, config, content):
    (base / "landmarks.json").write_text(content, encoding="utf-8")
    try:
        judge(base, config, "landmarks.json")
    finally:
        shutil.copyfile(SAMPLE / "landmarks.json", base / "landmarks.json")


# --------------------------------------------------------------------------- strokes.json

PARAM = {"depth_mm": number, "width_mm": number, "alpha": number, "A": number, "B": number,
         "bulge": st.one_of(st.sampled_from(["both", "left", "right"]), json_leaf),
         "profile": st.one_of(st.sampled_from(["paper", "balanced"]), json_leaf),
         "id": st.one_of(st.text(max_size=70), st.sampled_from(["forehead-1", "x", "a b", ""]), json_leaf)}


@SETTINGS
@given(data=st.data())
def test_strokes_structured(base, config, data):
    orig = json.loads((SAMPLE / "strokes.json").read_text())
    wr = [dict(w) for w in orig["wrinkles"]]
    for _ in range(data.draw(st.integers(1, 4), label="edits")):
        action = data.draw(st.sampled_from(["param", "points", "point", "drop", "dup", "unknown"]))
        i = data.draw(st.integers(0, max(len(wr) - 1, 0)))
        if not wr:
            break
        if action == "param":
            key = data.draw(st.sampled_from(sorted(PARAM)))
            wr[i][key] = data.draw(PARAM[key])
        elif action == "points":
            wr[i]["points"] = data.draw(st.one_of(st.lists(point(2), max_size=6), any_json))
        elif action == "point" and isinstance(wr[i].get("points"), list) and wr[i]["points"]:
            j = data.draw(st.integers(0, len(wr[i]["points"]) - 1))
            wr[i]["points"][j] = data.draw(point(2))
        elif action == "drop":
            wr.pop(i)
        elif action == "dup":
            wr.append(dict(wr[i]))
        else:
            wr[i][data.draw(st.text(max_size=8))] = data.draw(json_leaf)
    (base / "strokes.json").write_text(dumps({"wrinkles": wr}))
    try:
        judge(base, config, "strokes.json")
    finally:
        shutil.copyfile(SAMPLE / "strokes.json", base / "strokes.json")


@SETTINGS
@given(content=st.one_of(any_json.map(dumps), st.binary(max_size=200).map(lambda b: b.decode("latin-1")),
                         text_mutation((SAMPLE / "strokes.json").read_text())))
def test_strokes_raw(base, config, content):
    (base / "strokes.json").write_text(content, encoding="utf-8")
    try:
        judge(base, config, "strokes.json")
    finally:
        shutil.copyfile(SAMPLE / "strokes.json", base / "strokes.json")


# --------------------------------------------------------------------------- order.yaml

ORDER_VALUES = {
    "printer": st.one_of(st.sampled_from(["sandstone_color", "sla_resin", "mjf_pa12", "laser-cutter"]), json_leaf),
    "height_mm": number, "scale": number,
    "base": st.one_of(st.sampled_from(["none", "flat", "plinth", "pedestal"]), json_leaf),
    "hollow": st.one_of(st.booleans(), json_leaf),
    "scan_units": st.one_of(st.sampled_from(["mm", "cm", "m", "inch"]), json_leaf),
    "reference": json_leaf, "notes": st.one_of(st.text(max_size=50), json_leaf),
}

YAML_SNIPPETS = st.sampled_from([
    "height_mm: .nan\n", "height_mm: .inf\n", "scale: -.inf\n", "height_mm: 1.0e+400\n", "height_mm: -5\n",
    "height_mm: 1e308\n", "scale: 0\n", "printer: [a, b]\n", "? [a]\n: 1\n", "a: &x [1]\nb: *x\n", "- 1\n- 2\n",
    "!!python/object:os.system {}\n", "height_mm: !!binary aGVsbG8=\n", "notes: |\n  line\n bad indent\n",
    "\t\tprinter: x\n", "printer: sla_resin\nprinter: mjf_pa12\n", "%YAML 1.1\n---\nbase: flat\n...\n---\nb: 1\n",
    "height_mm: 0x64\n", "hollow: yes\n", "base: ~\n", "'unterminated\n",
])


@SETTINGS
@given(order=st.dictionaries(st.one_of(st.sampled_from(sorted(ORDER_VALUES)), st.text(max_size=8)),
                             st.none(), max_size=6), data=st.data())
def test_order_structured(base, config, order, data):
    doc = {k: data.draw(ORDER_VALUES.get(k, json_leaf), label=k) for k in order}
    try:
        text = yaml.safe_dump(doc, allow_unicode=data.draw(st.booleans()))
    except (yaml.YAMLError, OverflowError):
        text = "{}"
    (base / "order.yaml").write_text(text, encoding="utf-8")
    try:
        judge(base, config, "order.yaml")
    finally:
        shutil.copyfile(SAMPLE / "order.yaml", base / "order.yaml")


@SETTINGS
@given(content=st.one_of(YAML_SNIPPETS, st.binary(max_size=200).map(lambda b: b.decode("latin-1")),
                         text_mutation((SAMPLE / "order.yaml").read_text()),
                         st.tuples(YAML_SNIPPETS, text_mutation((SAMPLE / "order.yaml").read_text())).map("".join)))
def test_order_raw(base, config, content):
    (base / "order.yaml").write_text(content, encoding="utf-8")
    try:
        judge(base, config, "order.yaml")
    finally:
        shutil.copyfile(SAMPLE / "order.yaml", base / "order.yaml")


def test_yaml_alias_bomb_is_rejected_at_once(base, config):
    """A few lines expanding to 9^9 items (the "billion laughs"): rejected, not expanded (this hung)."""
    lines = ["a0: &a0 [x, x, x, x, x, x, x, x, x]"]
    lines += [f"a{i}: &a{i} [" + ", ".join([f"*a{i - 1}"] * 9) + "]" for i in range(1, 9)]
    (base / "order.yaml").write_text("\n".join(lines + ["height_mm: *a8"]) + "\n")
    try:
        with no_hang(10):
            r = check_folder(base, config)
        hits = [p for p in r.problems if p.file == "order.yaml" and p.code == "invalid-yaml"]
        assert hits and "aliases" in hits[0].message
    finally:
        shutil.copyfile(SAMPLE / "order.yaml", base / "order.yaml")


def test_integer_beyond_float_range_in_a_stroke(base, config):
    """A 400-digit integer is valid JSON and a JSON-Schema number; it raised OverflowError in the check."""
    d = json.loads((SAMPLE / "strokes.json").read_text())
    d["wrinkles"][0]["points"][0] = [10 ** 400, 300]
    (base / "strokes.json").write_text(json.dumps(d))
    try:
        r = check_folder(base, config)
        assert any(p.code == "nonfinite" and p.file == "strokes.json" for p in r.problems)
    finally:
        shutil.copyfile(SAMPLE / "strokes.json", base / "strokes.json")


def test_sample_files_stay_valid(base, config):
    """The property tests restore the sample files: the base folder is valid again."""
    assert check_folder(base, config).valid
    assert math.isfinite(json.loads((base / "landmarks.json").read_text())["photo"]["pronasale"][0])
