"""Strict JSON files of a customer folder: parse with the problems an operator can act on
(encoding, empty file, line and column of a syntax error, NaN/Infinity literals, duplicate
keys) and check against the folder's JSON schemas (``wrinkleproc/schemas``).  Used by the
validation, the annotation page, the suggestion merge and ``wrinkleproc align``."""

from __future__ import annotations

import json
from functools import lru_cache
from importlib import resources
from pathlib import Path
from typing import Any

import jsonschema

from wrinkleproc.errors import ProblemList


@lru_cache(maxsize=None)
def schema(name: str) -> dict:
    """The JSON schema ``wrinkleproc/schemas/<name>.schema.json``."""
    text = resources.files("wrinkleproc").joinpath("schemas", f"{name}.schema.json").read_text()
    return json.loads(text)


def _reject_constant(token: str):
    raise ValueError(f"'{token}' is not a number JSON allows")


def _no_duplicates(pairs):
    seen = {}
    for k, v in pairs:
        if k in seen:
            raise ValueError(f"the key '{k}' appears twice")
        seen[k] = v
    return seen


def read_json(pl: ProblemList, folder: Path, name: str, fix: str) -> Any | None:
    """Parse ``folder/name`` as strict JSON; record a problem (with line and column) and return None on failure."""
    path = folder / name
    try:
        text = path.read_bytes().decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        pl.error(name, f"is not UTF-8 text (byte {exc.start}).", "save the file as UTF-8 JSON.", "bad-encoding")
        return None
    except OSError as exc:
        pl.error(name, f"cannot be read ({exc.strerror}).", "check the file's permissions and copy it again.", "unreadable")
        return None
    if not text.strip():
        pl.error(name, "is empty.", fix, "empty-file")
        return None
    try:
        return json.loads(text, parse_constant=_reject_constant, object_pairs_hook=_no_duplicates)
    except json.JSONDecodeError as exc:
        pl.error(name, f"is not valid JSON: {exc.msg} at line {exc.lineno}, column {exc.colno}.", fix, "invalid-json")
    except (ValueError, RecursionError) as exc:
        pl.error(name, f"is not valid JSON: {exc}.", fix, "invalid-json")
    return None


def _where(path) -> str:
    parts = []
    for p in path:
        parts.append(f"[{p}]" if isinstance(p, int) else (f".{p}" if parts else str(p)))
    return "".join(parts) or "the top level"


def schema_problems(pl: ProblemList, name: str, data: Any, schema_name: str, fix: str) -> bool:
    """Validate ``data`` against a schema; one problem per violation.  Returns True if valid."""

    validator = jsonschema.Draft202012Validator(schema(schema_name))
    errors = sorted(validator.iter_errors(data), key=lambda e: list(map(str, e.absolute_path)))
    for err in errors[:20]:
        where = _where(err.absolute_path)
        if err.validator == "additionalProperties" and err.validator_value is False:
            msg = f"{where}: {err.message.replace('Additional properties are not allowed', 'unknown key(s)')}."
        elif err.validator == "not" and schema_name == "order":
            msg = "gives both height_mm and scale."
            fix = "keep only one of height_mm (figurine height) or scale (ratio to life size)."
        elif err.validator == "minItems" and where.endswith(".points"):
            msg = f"{where}: a stroke needs at least 2 points."
            fix = "draw the stroke again with at least two points, or delete it."
        else:
            msg = f"{where}: {err.message}."
        pl.error(name, msg, fix, "schema")
    return not errors
