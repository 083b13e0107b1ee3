"""``wrinkleproc suggest CUSTOMER_DIR [--write]``: arguments and the command."""

from __future__ import annotations

import argparse
import json
import sys

from wrinkleproc import folder as folder_rules
from wrinkleproc.config import load_config
from wrinkleproc.errors import WrinkleprocError
from wrinkleproc.suggest.customer import (
    STROKES,
    SUGGESTED,
    suggest_customer,
    write_accepted,
)
from wrinkleproc.suggest.detect import suggest_config


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("dir", metavar="CUSTOMER_DIR", help="customer folder (photo + landmarks.json)")
    parser.add_argument("--write", action="store_true",
                        help="also merge accepted suggestions into strokes.json (backup in .backup/, READY withdrawn)")
    parser.add_argument("--out", default=None, help="where to write the suggestions (default CUSTOMER_DIR/"
                        f"{SUGGESTED})")
    parser.add_argument("--png", default=None, help="also draw the suggestions over the photo into this PNG")
    parser.add_argument("--min-confidence", type=float, default=None,
                        help="--write accepts suggestions at least this confident (config suggest.accept_confidence)")
    parser.add_argument("--json", action="store_true", help="print the result as JSON")
    parser.add_argument("--config", default=None, help="configuration file (default config/config.yaml)")


def run(args) -> int:
    try:
        config = load_config(args.config)
        cfg = suggest_config(config)
        res, out = suggest_customer(args.dir, config, out=args.out, png=args.png)
        summary = None
        if args.write:
            thr = float(args.min_confidence if args.min_confidence is not None else cfg["accept_confidence"])
            summary = write_accepted(args.dir, res.strokes_json(), config, thr)
    except WrinkleprocError as exc:
        for line in exc.reasons:
            print(line, file=sys.stderr)
        return 2
    if args.json:
        print(json.dumps({"suggest": res.to_json(), "out": str(out), "write": summary}, indent=2))
        return 0
    cid = folder_rules.customer_id(args.dir)
    print(f"{cid}: {len(res.wrinkles)} suggested stroke(s) in {res.seconds:.1f} s"
          + (f" -> {out}" if res.wrinkles else " (nothing written)"))
    for w in res.wrinkles:
        print(f"  {w['id']:<22} conf {w['confidence']:.2f}  depth {w['depth_mm']:.2f} mm  width {w['width_mm']:.2f} mm"
              f"  A {w['A']:g}  B {w['B']:g}  {w['bulge']}")
    for n in res.notes:
        print(f"  note: {n}")
    if summary is not None:
        print(f"{cid}/{STROKES}: added {len(summary['added'])} suggestion(s)"
              + (f" ({', '.join(summary['added'])})" if summary["added"] else "")
              + (f"; backup {', '.join(summary['backups'])}" if summary["backups"] else ""))
        for sk in summary["skipped"]:
            print(f"  not added: {sk}")
        if summary["ready_withdrawn"]:
            print(f"{cid}/READY: withdrawn (strokes.json changed); review the strokes and mark the folder ready again.")
    elif res.wrinkles:
        print("  strokes.json unchanged; review the suggestions (wrinkleproc annotate) or rerun with --write.")
    return 0
