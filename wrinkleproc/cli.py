"""The ``wrinkleproc`` command line.

Each subcommand lives in the module of its stage, which provides
``add_arguments(parser)`` and ``run(args) -> int``; this file only lists them, so stages
can be developed independently and a missing optional dependency fails only the command
that needs it.
"""

from __future__ import annotations

import argparse
import importlib
import sys

# name -> (module, one-line help)
COMMANDS: dict[str, tuple[str, str]] = {
    "check": ("wrinkleproc.validate", "validate customer folders without changing them"),
    "align": ("wrinkleproc.alignment", "align scan and photo, project the strokes onto the scan"),
    "carve": ("wrinkleproc.carving", "carve wrinkles from strokes3d.json into a mesh"),
    "repair": ("wrinkleproc.repair", "repair a scan into a closed, printable solid"),
    "inspect": ("wrinkleproc.inspect", "printability checks of a mesh against a printer profile"),
    "process": ("wrinkleproc.pipeline", "run every stage for one customer"),
    "nightly": ("wrinkleproc.nightly", "the nightly batch run over the queue (Snakemake)"),
    "annotate": ("wrinkleproc.annotate", "serve the annotation page for one customer folder"),
    "suggest": ("wrinkleproc.suggest", "suggest wrinkle strokes from the photo"),
    "models": ("wrinkleproc.facemesh", "fetch and check the face landmark model files (once, from PyPI)"),
}


def build_parser() -> tuple[argparse.ArgumentParser, dict[str, object]]:
    from wrinkleproc import __version__

    parser = argparse.ArgumentParser(prog="wrinkleproc", description="wrinkleproc: face scan + portrait photo -> print-ready figurine with real wrinkles.")
    parser.add_argument("--version", action="version", version=f"wrinkleproc {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    modules: dict[str, object] = {}
    for name, (modname, help_) in COMMANDS.items():
        try:
            mod = importlib.import_module(modname)
        except ModuleNotFoundError as exc:
            if exc.name and exc.name.startswith("wrinkleproc"):
                continue  # stage not built yet
            raise
        if not hasattr(mod, "add_arguments"):
            continue
        p = sub.add_parser(name, help=help_, description=help_)
        mod.add_arguments(p)
        modules[name] = mod
    return parser, modules


def main(argv: list[str] | None = None) -> int:
    parser, modules = build_parser()
    args = parser.parse_args(argv)
    if not args.command:
        parser.print_help()
        return 2
    return int(modules[args.command].run(args) or 0)


if __name__ == "__main__":
    sys.exit(main())
