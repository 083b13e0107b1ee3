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

from wrinkleproc import __version__
from wrinkleproc.errors import EXIT_REJECTED, WrinkleprocError, report_problems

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


def build_parser(command: str | None = None) -> argparse.ArgumentParser:
    """The parser with every subcommand listed; only ``command``'s module is imported (to
    add its arguments), so a missing optional dependency fails only the command that
    needs it and ``wrinkleproc check`` does not pay for the report's imports."""
    parser = argparse.ArgumentParser(prog="wrinkleproc", description="wrinkleproc: face scan + portrait photo -> "
                                     "print-ready figurine with real wrinkles.")
    parser.add_argument("--version", action="version", version=f"wrinkleproc {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, (modname, help_) in COMMANDS.items():
        p = sub.add_parser(name, help=help_, description=help_)
        if name == command:
            importlib.import_module(modname).add_arguments(p)
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    command = next((a for a in argv if not a.startswith("-")), None)
    parser = build_parser(command if command in COMMANDS else None)
    args = parser.parse_args(argv)
    if not args.command:
        parser.print_help()
        return EXIT_REJECTED
    module = importlib.import_module(COMMANDS[args.command][0])
    try:
        return int(module.run(args) or 0)
    except WrinkleprocError as exc:  # a command that lets an operator-facing error escape
        return report_problems(exc)
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
