"""What carving returns: the carved arrays and statistics per wrinkle (summary.json "carving")."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

import numpy as np

from wrinkleproc.carving.line import DEFAULT_TARGET


@dataclass
class WrinkleStats:
    """Per-wrinkle statistics (mm, mm², mm³)."""

    id: str
    length_mm: float
    depth_mm: float
    width_mm: float
    alpha: float
    A: float
    B: float
    bulge: str
    profile: str
    region_area_mm2: float = 0.0
    vertices_moved: int = 0
    triangles_added: int = 0
    deepest_mm: float = 0.0          # deepest displacement achieved on the mesh inside the region
    deepest_pct_of_d0: float = 0.0
    net_volume_mm3: float = 0.0      # measured: sum over vertices of S_i * vertex area
    net_volume_analytic_mm3: float = 0.0  # shape.net_volume (ends' caps excluded)
    folded_faces: int = 0            # its triangles turned over by the displacement (carve.folded_faces)

    def to_json(self) -> dict:
        return asdict(self)


@dataclass
class CarveResult:
    """Carved mesh and statistics.

    vertices : (n', 3) float64 -- the input's vertices first (same order), new ones after
    faces    : (m', 3) int64 -- untouched input faces first (input order), new ones after
    """

    vertices: np.ndarray
    faces: np.ndarray
    wrinkles: list[WrinkleStats] = field(default_factory=list)
    triangles_in: int = 0
    triangles_out: int = 0
    vertices_added: int = 0
    refine_passes: int = 0
    work_faces: int = 0             # input faces copied into the local work set
    work_rings: int = 0
    region_share: float = 0.0       # share of the input surface area inside any region
    volume_change_mm3: float = 0.0  # measured net volume change of all wrinkles together
    max_displacement_mm: float = 0.0
    seconds: float = 0.0
    k: float = 8.0
    floor_mm: float = 0.02
    target: str = DEFAULT_TARGET

    @property
    def triangles_added(self) -> int:
        return self.triangles_out - self.triangles_in

    def to_json(self) -> dict:
        return {
            "triangles_in": self.triangles_in,
            "triangles_out": self.triangles_out,
            "triangles_added": self.triangles_added,
            "vertices_added": self.vertices_added,
            "refine_passes": self.refine_passes,
            "work_faces": self.work_faces,
            "work_rings": self.work_rings,
            "region_share": self.region_share,
            "volume_change_mm3": self.volume_change_mm3,
            "max_displacement_mm": self.max_displacement_mm,
            "seconds": self.seconds,
            "k": self.k,
            "floor_mm": self.floor_mm,
            "target": self.target,
            "wrinkles": [w.to_json() for w in self.wrinkles],
        }
