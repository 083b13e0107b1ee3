"""The batch summary: one row per customer folder found in the queue.

``results/batches/<timestamp>/summary.html`` (+ ``.tsv``, ``.json``): a header with the
date, the counts and the software versions, then a row per folder — ok, warn, rejected
(reason), unprintable (failed checks), error (log link), waiting (no READY) — with a
thumbnail and links to the report and the STL.  It reads only what exists, so it is
written even when some customers failed.
"""

from __future__ import annotations

import csv
import html
import io
import os
import time
from pathlib import Path

from wrinkleproc.fileio import write_json, write_text
from wrinkleproc.folder import CUSTOMER_ID, READY
from wrinkleproc.summary import read_summary, versions

ORDER = ("error", "rejected", "unprintable", "warn", "ok", "waiting")


def _rel(target: Path, start: Path) -> str:
    return os.path.relpath(target, start)


def collect(queue: str | Path, results: str | Path) -> list[dict]:
    """One row per folder in the queue (sorted by customer id)."""
    queue, results = Path(queue), Path(results)
    rows = []
    folders = sorted(p for p in queue.iterdir() if p.is_dir() and not p.name.startswith(".")) if queue.is_dir() else []
    for folder in folders:
        c = folder.name
        out = results / c
        row = {"customer": c, "status": None, "reasons": [], "warnings": [], "printer": None, "alignment_rms_pct_eye": None,
               "wrinkles": None, "wrinkles_visible": None, "triangles": None, "failed_checks": [],
               "report": None, "stl": None, "thumbnail": None, "log": None, "summary": None}
        summary = out / "summary.json"
        if not CUSTOMER_ID.match(c):  # the workflow skips it (its name cannot be a result folder)
            row["status"] = "rejected"
            row["reasons"] = [f"the folder name '{c}' is not a valid customer id: rename the folder using letters, "
                              "digits, '.', '_' or '-' (at most 64, starting with a letter or digit)"]
        elif not (folder / READY).exists():
            row["status"] = "waiting"
            row["reasons"] = ["no READY file: the folder is not complete yet"]
        elif summary.exists():
            s = read_summary(summary)
            if s is None:
                row["status"] = "error"
                row["reasons"] = ["summary.json is unreadable; rerun the customer"]
            else:
                row.update(status=s.get("status"), reasons=s.get("reasons", []), printer=s.get("printer"),
                           warnings=s.get("warnings", []))  # a `warn` may rest on warnings alone
                al = s.get("alignment") or {}
                row["alignment_rms_pct_eye"] = al.get("rms_pct_eye")
                ws = s.get("wrinkles") or []
                row["wrinkles"] = len(ws)
                row["wrinkles_visible"] = sum(bool(w.get("visible")) for w in ws)
                row["triangles"] = (s.get("mesh") or {}).get("triangles")
                row["failed_checks"] = [c["name"] for c in s.get("checks", []) if c.get("status") == "fail"]
                row["summary"] = str(summary)
                for key, name in (("report", "report.html"), ("stl", "figurine.stl")):
                    if (out / name).exists():
                        row[key] = str(out / name)
                for name in ("previews/front_after.png", "overlay.png"):
                    if (out / name).exists():
                        row["thumbnail"] = str(out / name)
                        break
        else:
            logs = [p for p in (results / "logs" / c / "build.log", results / "logs" / c / "validate.log") if p.exists()]
            if logs:
                row["status"] = "error"
                row["log"] = str(logs[0])
                row["reasons"] = ["the build failed or did not finish: see the log"]
            else:  # e.g. moved into the queue while the run was building: nothing for an operator to do
                row["status"] = "waiting"
                row["reasons"] = ["not built yet (it arrived during the run, or the run stopped before it): "
                                  "the next nightly run builds it"]
        if row["status"] == "error" and row["log"] is None:
            log = results / "logs" / c / "build.log"
            row["log"] = str(log) if log.exists() else None
        rows.append(row)
    return rows


def write_batch_summary(queue, results, html_path, *, batch_id: str | None = None) -> dict:
    """Write summary.html, summary.tsv and summary.json next to ``html_path``; returns the JSON."""
    html_path = Path(html_path)
    out_dir = html_path.parent
    rows = collect(queue, results)
    counts = {k: sum(r["status"] == k for r in rows) for k in ORDER}
    data = {"batch": batch_id or out_dir.name, "date": time.strftime("%Y-%m-%d %H:%M:%S %Z"),
            "queue": str(queue), "results": str(results), "counts": counts, "customers": rows,
            "versions": versions(),
            "needs_operator": [r["customer"] for r in rows if r["status"] in ("rejected", "unprintable", "error")]}
    write_json(out_dir / "summary.json", data)
    buf = io.StringIO()
    w = csv.writer(buf, delimiter="\t", lineterminator="\n")
    cols = ["customer", "status", "printer", "alignment_rms_pct_eye", "wrinkles", "wrinkles_visible", "triangles",
            "failed_checks", "reasons", "report", "stl", "log", "warnings"]  # new columns at the end
    w.writerow(cols)
    for r in rows:
        w.writerow([("; ".join(r[c]) if isinstance(r[c], list) else ("" if r[c] is None else r[c])) for c in cols])
    write_text(out_dir / "summary.tsv", buf.getvalue())
    write_text(html_path, render_html(data, out_dir))
    return data


COLOURS = {"ok": "#e6f4ea", "warn": "#fef7e0", "rejected": "#fce8e6", "unprintable": "#f3e8fd", "error": "#e8eaed",
           "waiting": "#e8f0fe"}


def _warning_text(line: str) -> str:
    """A summary warning as the table shows it: "[warning] " dropped (the grey says it)."""
    return line[len("[warning] "):] if line.startswith("[warning] ") else line


def render_html(data: dict, out_dir: Path) -> str:
    e = html.escape
    c = data["counts"]
    head = " · ".join(f"<b>{c[k]}</b> {k}" for k in ORDER)
    rows = []
    for r in sorted(data["customers"], key=lambda r: (ORDER.index(r["status"]) if r["status"] in ORDER else 9,
                                                     r["customer"])):
        link = lambda p, label: f'<a href="{e(_rel(Path(p), out_dir))}">{label}</a>' if p else ""  # noqa: E731
        thumb = (f'<img src="{e(_rel(Path(r["thumbnail"]), out_dir))}" height="90" alt="">' if r["thumbnail"] else "")
        rms = f"{r['alignment_rms_pct_eye']:.1f} %" if isinstance(r["alignment_rms_pct_eye"], (int, float)) else ""
        wr = f"{r['wrinkles_visible']}/{r['wrinkles']} visible" if r["wrinkles"] is not None else ""
        # the reasons, then the warnings (a customer can be `warn` for warnings alone: an automatic
        # landmark, a clipped stroke), at most six lines; the rest in the report
        notes = [(x, "") for x in r["reasons"]] + [(_warning_text(x), " class='w'") for x in r.get("warnings", [])]
        reasons = "".join(f"<li{cls}>{e(x)}</li>" for x, cls in notes[:6])
        if len(notes) > 6:
            reasons += f"<li class='w'>… {len(notes) - 6} more in the report</li>"
        rows.append(
            f"<tr style='background:{COLOURS.get(r['status'], '#fff')}'><td>{thumb}</td><td><b>{e(r['customer'])}</b></td>"
            f"<td>{e(str(r['status']))}</td><td>{e(r['printer'] or '')}</td><td>{rms}</td><td>{wr}</td>"
            f"<td><ul>{reasons}</ul></td><td>{link(r['report'], 'report')} {link(r['stl'], 'STL')} "
            f"{link(r['log'], 'log')}</td></tr>")
    versions = ", ".join(f"{k} {v}" for k, v in data["versions"].items() if v)
    return f"""<!doctype html><html lang="en"><head><meta charset="utf-8"><title>Batch {e(data['batch'])}</title>
<style>body{{font:14px/1.4 system-ui,sans-serif;margin:20px}} table{{border-collapse:collapse;width:100%}}
td,th{{border:1px solid #dadce0;padding:4px 8px;vertical-align:top;text-align:left}} th{{background:#f1f3f4}}
ul{{margin:0;padding-left:16px}} .v{{color:#5f6368;font-size:12px}} li.w{{color:#5f6368}}</style></head><body>
<h1>Nightly batch {e(data['batch'])}</h1>
<p>{e(data['date'])} · queue <code>{e(data['queue'])}</code> · {head}</p>
<p>Needs an operator: {e(', '.join(data['needs_operator']) or 'nobody')}</p>
<p class="v">{e(versions)}</p>
<table><tr><th></th><th>customer</th><th>status</th><th>printer</th><th>landmark RMS</th><th>wrinkles</th>
<th>reasons and warnings</th><th>files</th></tr>
{''.join(rows)}
</table></body></html>
"""
