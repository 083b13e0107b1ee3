"""Configuration: one validated configuration, its defaults in one place.

``config/config.yaml`` holds **every** default (the workflow's configuration and every
command's); nothing in the code repeats them.  :func:`load_config` merges a user file and
overrides over it and validates the result against ``workflow/schemas/config.schema.yaml``
(types and ranges of every key; unknown keys are refused, so a typo cannot silently fall
back to a default).  Stages read their part with :func:`section`, which also accepts a
partial configuration (tests, library callers) and fills the rest from the defaults.
"""

from __future__ import annotations

import copy
import os
from functools import lru_cache
from pathlib import Path
from typing import Any

import jsonschema
import yaml

REPO_ROOT = Path(__file__).resolve().parents[1]
DEFAULT_CONFIG = REPO_ROOT / "config" / "config.yaml"
DEFAULT_PRINTERS = REPO_ROOT / "config" / "printers.yaml"
CONFIG_SCHEMA = REPO_ROOT / "workflow" / "schemas" / "config.schema.yaml"


class ConfigError(ValueError):
    """The configuration file is unreadable or breaks the schema (the message says where)."""


def deep_merge(base: dict, override: dict) -> dict:
    """``base`` with ``override`` merged in, recursively for nested mappings (new dict)."""
    out = copy.deepcopy(base)
    for key, value in (override or {}).items():
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = deep_merge(out[key], value)
        else:
            out[key] = copy.deepcopy(value)
    return out


def _read_yaml(path: Path) -> dict:
    try:
        with open(path, encoding="utf-8") as fh:
            data = yaml.safe_load(fh) or {}
    except (OSError, yaml.YAMLError) as exc:
        raise ConfigError(f"{path}: cannot be read as YAML ({exc})") from exc
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: expected a mapping at the top level")
    return data


@lru_cache(maxsize=1)
def _defaults() -> dict:
    if not DEFAULT_CONFIG.exists():
        raise FileNotFoundError(
            f"default configuration {DEFAULT_CONFIG} not found: install wrinkleproc from its "
            "repository with `python -m pip install -e .`"
        )
    return _read_yaml(DEFAULT_CONFIG)


@lru_cache(maxsize=1)
def _schema() -> dict:
    return _read_yaml(CONFIG_SCHEMA)


def defaults() -> dict:
    """A copy of ``config/config.yaml``: every default."""
    return copy.deepcopy(_defaults())


def validate_config(cfg: dict, source: str = "configuration") -> None:
    """Raise :class:`ConfigError` naming the first key that breaks the schema."""
    validator = jsonschema.Draft202012Validator(_schema())
    errors = sorted(validator.iter_errors(cfg), key=lambda e: list(map(str, e.absolute_path)))
    if errors:
        err = errors[0]
        where = ".".join(map(str, err.absolute_path)) or "the top level"
        more = f" (and {len(errors) - 1} more)" if len(errors) > 1 else ""
        raise ConfigError(f"{source}: {where}: {err.message}{more}")


def load_config(path: str | os.PathLike | None = None, overrides: dict | None = None) -> dict[str, Any]:
    """Defaults from ``config/config.yaml``, then ``path`` (or ``$WRINKLEPROC_CONFIG``),
    then ``overrides``; validated.  Raises :class:`ConfigError`."""
    cfg = defaults()
    path = path or os.environ.get("WRINKLEPROC_CONFIG")
    source = "config/config.yaml"
    if path and Path(path).resolve() != DEFAULT_CONFIG:
        cfg = deep_merge(cfg, _read_yaml(Path(path)))
        source = str(path)
    if overrides:
        cfg = deep_merge(cfg, overrides)
    validate_config(cfg, source)
    return cfg


def section(config: dict | None, name: str) -> dict:
    """One part of the configuration (``"alignment"``, ``"print.repair"``, ...): the
    defaults of that part with whatever ``config`` (whole or partial; None = defaults)
    sets merged over them."""
    base: Any = _defaults()
    given: Any = config or {}
    for key in name.split("."):
        base = (base or {}).get(key) or {}
        given = (given or {}).get(key) or {} if isinstance(given, dict) else {}
    return deep_merge(base, given)


def switch(value, name: str) -> str:
    """An on/off stage switch of config or order.yaml: ``auto`` (also true) or ``off`` (also
    false or empty); ValueError naming the key otherwise."""
    if value is False or value is None:
        return "off"
    if value is True:
        return "auto"
    v = str(value).strip().lower()
    if v not in ("auto", "off"):
        raise ValueError(f"{name} must be auto or off, got {value!r}")
    return v


def load_printers(path: str | os.PathLike | None = None) -> dict[str, dict]:
    """Printer profiles from ``config/printers.yaml`` keyed by name."""
    data = _read_yaml(Path(path) if path else DEFAULT_PRINTERS)
    return data.get("printers", data)
