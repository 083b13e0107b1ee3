"""What repair found and did (:class:`RepairReport`), its settings and its refusals."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

import numpy as np

from wrinkleproc.config import section
from wrinkleproc.errors import MeshRejected, Problem


def settings_with(settings: dict | None) -> dict:
    """Repair settings: ``print.repair`` of config/config.yaml (every default is there,
    documented in config/README.md) with ``settings`` merged over it."""
    return {**section(None, "print.repair"), **(settings or {})}


def repair_settings(cfg: dict | None) -> dict:
    """The ``print.repair`` section of the configuration (defaults from config/config.yaml)."""
    return section(cfg, "print.repair")


@dataclass
class RepairReport:
    """What repair found and did. ``before``/``after`` are :func:`diagnose` dicts;
    ``proof`` is manifold3d's verdict on the output; ``actions`` in order of execution;
    ``kept`` is the comparison with the input (:class:`Kept`); ``relief_back`` the flat
    back closing a relief (``base: relief``; not the wrinkle gain)."""

    customer: str
    file: str
    before: dict
    after: dict = field(default_factory=dict)
    proof: dict = field(default_factory=dict)
    actions: list[str] = field(default_factory=list)
    neck: dict | None = None
    holes_closed: int = 0
    debris_removed: int = 0
    shells_flipped: int = 0
    self_intersections_removed: int = 0
    warnings: list[str] = field(default_factory=list)
    seconds: float = 0.0
    kept: dict = field(default_factory=dict)
    relief_back: dict | None = None

    def to_json(self) -> dict:
        d = asdict(self)
        for key in ("neck", "relief_back"):
            if d[key] is not None:
                d[key] = {k: (np.asarray(v).tolist() if isinstance(v, np.ndarray) else v) for k, v in d[key].items()}
        return d


def reject(customer: str, file: str, message: str, fix: str, code: str) -> MeshRejected:
    return MeshRejected(Problem(customer, file, message, fix, code))


#: the one action of an input that is already a proven solid (fast path)
UNCHANGED = "already a closed, outward-oriented solid: nothing to repair"
