"""Operator-facing problems and the exceptions that carry them.

A :class:`Problem` is one line an operator can act on: which customer, which file, what
is wrong, and how to fix it.  Stages raise :class:`InputError` (the customer's input is
wrong: status ``rejected``) or :class:`MeshRejected` (the scan cannot become a printable
solid: status ``rejected``) with one or more problems; anything else that escapes a stage
is an internal error (status ``error``) and is logged with its traceback, never shown to
the operator as the reason.
"""

from __future__ import annotations

import sys
from dataclasses import asdict, dataclass, field

#: exit codes of every command (README "Commands"): one outcome, one code
EXIT_OK, EXIT_INTERNAL, EXIT_REJECTED, EXIT_UNPRINTABLE = 0, 1, 2, 3
EXIT_CODES = {"ok": EXIT_OK, "warn": EXIT_OK, "rejected": EXIT_REJECTED, "unprintable": EXIT_UNPRINTABLE,
              "error": EXIT_INTERNAL}


def exit_code(status: str) -> int:
    """The exit code of an outcome (ok / warn / rejected / unprintable / error)."""
    return EXIT_CODES.get(status, EXIT_INTERNAL)


@dataclass(frozen=True)
class Problem:
    """One thing wrong with a customer's input.

    customer : customer id (folder name)
    file     : file name inside the customer folder ("" for the folder itself)
    message  : what is wrong, in shop language
    fix      : what the operator should do about it
    code     : stable machine-readable code (e.g. ``missing-file``), for tests and scripts
    severity : ``error`` (the folder is rejected) or ``warning`` (processed, flagged)
    """

    customer: str
    file: str
    message: str
    fix: str
    code: str
    severity: str = "error"

    def line(self) -> str:
        where = "/".join(x for x in (self.customer, self.file) if x) or "input"
        tag = "" if self.severity == "error" else f"[{self.severity}] "
        return f"{tag}{where}: {self.message} Fix: {self.fix}"

    def to_json(self) -> dict:
        return asdict(self)


class WrinkleprocError(Exception):
    """Base class of the errors that carry operator-facing problems."""

    status = "error"

    def __init__(self, problems: list[Problem] | Problem | str):
        if isinstance(problems, Problem):
            problems = [problems]
        elif isinstance(problems, str):
            problems = [Problem("", "", problems, "see the log", "error")]
        self.problems: list[Problem] = list(problems)
        super().__init__("\n".join(p.line() for p in self.problems))

    @property
    def reasons(self) -> list[str]:
        return [p.line() for p in self.problems]


class InputError(WrinkleprocError):
    """The customer's folder is wrong; the operator must fix it (status ``rejected``)."""

    status = "rejected"


class MeshRejected(WrinkleprocError):
    """The scan cannot be made into a printable solid (status ``rejected``)."""

    status = "rejected"


@dataclass
class ProblemList:
    """Collects problems while validating; ``raise_if_errors`` turns them into InputError."""

    customer: str
    problems: list[Problem] = field(default_factory=list)

    def error(self, file: str, message: str, fix: str, code: str) -> None:
        self.problems.append(Problem(self.customer, file, message, fix, code, "error"))

    def warn(self, file: str, message: str, fix: str, code: str) -> None:
        self.problems.append(Problem(self.customer, file, message, fix, code, "warning"))

    @property
    def errors(self) -> list[Problem]:
        return [p for p in self.problems if p.severity == "error"]

    @property
    def warnings(self) -> list[Problem]:
        return [p for p in self.problems if p.severity == "warning"]

    def raise_if_errors(self) -> None:
        if self.errors:
            raise InputError(self.errors)


def report_problems(exc: WrinkleprocError, stream=None) -> int:
    """Print an error's problems, one line each (to stderr); return its exit code."""
    for line in exc.reasons:
        print(line, file=stream or sys.stderr)
    return exit_code(exc.status)
