"""Configuration: ``config/config.yaml`` (defaults) merged with a user file and overrides."""

from __future__ import annotations

import copy
import os
from pathlib import Path
from typing import Any

import yaml

REPO_ROOT = Path(__file__).resolve().parents[1]
DEFAULT_CONFIG = REPO_ROOT / "config" / "config.yaml"
DEFAULT_PRINTERS = REPO_ROOT / "config" / "printers.yaml"


def deep_merge(base: dict, override: dict) -> dict:
    out = copy.deepcopy(base)
    for key, value in (override or {}).items():
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = deep_merge(out[key], value)
        else:
            out[key] = copy.deepcopy(value)
    return out


def _read_yaml(path: Path) -> dict:
    with open(path, encoding="utf-8") as fh:
        data = yaml.safe_load(fh) or {}
    if not isinstance(data, dict):
        raise ValueError(f"{path}: expected a mapping at the top level")
    return data


def load_config(path: str | os.PathLike | None = None, overrides: dict | None = None) -> dict[str, Any]:
    """Defaults from the repository's ``config/config.yaml``, then ``path`` (or
    ``$WRINKLEPROC_CONFIG``), then ``overrides``."""
    if not DEFAULT_CONFIG.exists():
        raise FileNotFoundError(
            f"default configuration {DEFAULT_CONFIG} not found: install wrinkleproc from its "
            "repository with `python -m pip install -e .`"
        )
    cfg = _read_yaml(DEFAULT_CONFIG)
    path = path or os.environ.get("WRINKLEPROC_CONFIG")
    if path and Path(path).resolve() != DEFAULT_CONFIG:
        cfg = deep_merge(cfg, _read_yaml(Path(path)))
    if overrides:
        cfg = deep_merge(cfg, overrides)
    return cfg


def load_printers(path: str | os.PathLike | None = None) -> dict[str, dict]:
    """Printer profiles from ``config/printers.yaml`` keyed by name."""
    data = _read_yaml(Path(path) if path else DEFAULT_PRINTERS)
    return data.get("printers", data)
