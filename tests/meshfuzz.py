"""Mesh mutations for fuzzing repair and the print stages (tests/test_fuzz_mesh.py,
benchmarks/bench_fuzz.py).

Each mutation is a pure function ``(vertices (n, 3) float64, faces (m, 3) int64, rng,
strength) -> (vertices, faces)`` imitating one way real scans arrive broken: holes punched,
faces flipped / duplicated / degenerate / dropped, vertices jittered, extra shells inside,
outside or far away, wrong units, extra faces that make non-manifold edges.  ``strength``
in [0, 1] scales how much is done.  :func:`mutate` applies a list of them in order;
:data:`EXTREMES` are whole-mesh degenerate inputs (one triangle, all vertices equal, 10⁶×
scale, 1e30 coordinates).  Hypothesis strategies are in the test module; the benchmark
draws plans with :func:`random_plan`.
"""

from __future__ import annotations

import numpy as np
import trimesh

from wrinkleproc.synthetic import HeadParams, head_mesh


def small_head(n_theta: int = 96, rows: int = 70, dome: int = 24) -> trimesh.Trimesh:
    """The synthetic head (open at the neck, mm) at low resolution: ≈ 18k triangles by default."""
    return head_mesh(HeadParams(n_theta=n_theta, n_face_rows=rows, n_dome_rows=dome))


def _extent(v: np.ndarray) -> float:
    return float(np.ptp(v, axis=0).max()) if len(v) else 1.0


def _centres(v, f):
    return v[f].mean(axis=1)


def punch_holes(v, f, rng, s):
    """Remove the faces within a random radius (2–40 mm at full strength, relative to a
    240 mm head) of 1–4 random surface points."""
    c = _centres(v, f)
    keep = np.ones(len(f), dtype=bool)
    scale = _extent(v) / 240.0
    for _ in range(1 + int(3 * s * rng.random())):
        p = c[rng.integers(len(c))]
        r = scale * (2.0 + 38.0 * s * rng.random())
        keep &= np.linalg.norm(c - p, axis=1) > r
    return v, f[keep] if keep.any() else f


def flip_faces(v, f, rng, s):
    """Reverse the winding of random faces (isolated ones, or a whole patch)."""
    f = f.copy()
    if rng.random() < 0.5:
        idx = rng.choice(len(f), max(1, int(0.05 * s * len(f))), replace=False)
    else:
        c = _centres(v, f)
        p = c[rng.integers(len(c))]
        idx = np.flatnonzero(np.linalg.norm(c - p, axis=1) < _extent(v) * (0.02 + 0.2 * s))
    f[idx] = f[idx][:, ::-1]
    return v, f


def flip_all(v, f, rng, s):
    """The whole mesh inside out."""
    return v, f[:, ::-1].copy()


def duplicate_faces(v, f, rng, s):
    """Append copies of random faces (some with reversed winding)."""
    idx = rng.choice(len(f), max(1, int(0.3 * s * len(f))), replace=True)
    dup = f[idx].copy()
    rev = rng.random(len(dup)) < 0.3
    dup[rev] = dup[rev][:, ::-1]
    return v, np.vstack([f, dup])


def degenerate_faces(v, f, rng, s):
    """Append zero-area faces (a repeated vertex, or three collinear vertices) and collapse
    a few edges in place (two corners on one point)."""
    k = max(1, int(0.02 * s * len(f)) + 1)
    a = rng.integers(len(v), size=k)
    b = rng.integers(len(v), size=k)
    rep = np.column_stack([a, a, b])
    mid = 0.5 * (v[a] + v[b])
    nv = np.vstack([v, mid])
    col = np.column_stack([a, len(v) + np.arange(k), b])
    f2 = f.copy()
    hit = rng.choice(len(f2), k, replace=False) if k < len(f2) else np.arange(len(f2))
    nv[f2[hit, 1]] = nv[f2[hit, 0]]  # collapse an edge of random faces
    return nv, np.vstack([f2, rep, col])


def jitter(v, f, rng, s):
    """Gaussian noise on every vertex, up to 0.5 % of the size."""
    return v + rng.normal(0.0, 0.005 * s * _extent(v), v.shape), f


def extra_shell(v, f, rng, s):
    """Add a closed sphere: inside the head, overlapping its surface, or outside near it."""
    ext = _extent(v)
    centre = v.mean(axis=0)
    where = rng.integers(3)
    r = ext * (0.03 + 0.2 * s * rng.random())
    if where == 0:
        c = centre
    elif where == 1:
        c = v[rng.integers(len(v))]
    else:
        c = centre + ext * (0.6 + rng.random()) * _unit(rng.normal(size=3))
    sph = trimesh.creation.icosphere(2, radius=r)
    return np.vstack([v, sph.vertices + c]), np.vstack([f, sph.faces + len(v)])


def far_offset(v, f, rng, s):
    """A small triangle fan or part of the mesh copied 10³–10⁶ sizes away (stray data)."""
    ext = _extent(v)
    far = ext * 10.0 ** (3 + 3 * s * rng.random()) * _unit(rng.normal(size=3))
    idx = rng.choice(len(f), max(1, min(len(f), int(1 + 50 * s))), replace=False)
    sub = f[idx]
    used, inv = np.unique(sub, return_inverse=True)
    return np.vstack([v, v[used] + far]), np.vstack([f, inv.reshape(-1, 3) + len(v)])


def units_cm(v, f, rng, s):
    """The scan in centimetres (or metres at high strength) while mm is assumed."""
    return v * (0.1 if s < 0.7 else 0.001), f


def scale_up(v, f, rng, s):
    """The scan 10–10⁶ times too large (micrometre export, a unit bug)."""
    return v * 10.0 ** (1 + 5 * s), f


def nonmanifold_faces(v, f, rng, s):
    """Extra faces on existing edges (fins: a third vertex near the edge, or anywhere): each
    makes an edge shared by three faces, like a scanner's stitching error (issue 22)."""
    k = max(1, int(20 + 600 * s))
    rows = rng.choice(len(f), k)
    j = rng.integers(3, size=k)
    a = f[rows, j]
    b = f[rows, (j + 1) % 3]
    if rng.random() < 0.5:
        # a fin: a new vertex off the edge's midpoint
        mid = 0.5 * (v[a] + v[b]) + rng.normal(0.0, 0.01 * _extent(v), (k, 3))
        nv = np.vstack([v, mid])
        c = len(v) + np.arange(k)
    else:
        nv = v
        c = rng.integers(len(v), size=k)
    ok = (c != a) & (c != b)
    return nv, np.vstack([f, np.column_stack([a, b, c])[ok]])


def drop_faces(v, f, rng, s):
    """Drop random single faces (many one-triangle holes)."""
    keep = rng.random(len(f)) > 0.05 * s + 0.001
    return v, f[keep] if keep.any() else f


def _unit(x):
    n = np.linalg.norm(x)
    return x / n if n > 0 else np.array([1.0, 0.0, 0.0])


MUTATIONS = {
    "punch_holes": punch_holes, "flip_faces": flip_faces, "flip_all": flip_all,
    "duplicate_faces": duplicate_faces, "degenerate_faces": degenerate_faces, "jitter": jitter,
    "extra_shell": extra_shell, "far_offset": far_offset, "units_cm": units_cm, "scale_up": scale_up,
    "nonmanifold_faces": nonmanifold_faces, "drop_faces": drop_faces,
}


def one_triangle(v, f, rng, s):
    return np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0]]) * 100.0, np.array([[0, 1, 2]])


def all_equal(v, f, rng, s):
    return np.zeros_like(v) + 3.0, f


def huge_coordinates(v, f, rng, s):
    return v * 1e30 / _extent(v), f


def million_scale(v, f, rng, s):
    return v * 1e6, f


EXTREMES = {"one_triangle": one_triangle, "all_equal": all_equal, "huge_coordinates": huge_coordinates,
            "million_scale": million_scale}
ALL = {**MUTATIONS, **EXTREMES}


def mutate(mesh: trimesh.Trimesh, plan: list[tuple[str, float]], seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Apply ``plan`` = [(mutation name, strength), ...] in order to a copy of ``mesh``."""
    rng = np.random.default_rng(seed)
    v = np.asarray(mesh.vertices, dtype=np.float64).copy()
    f = np.asarray(mesh.faces, dtype=np.int64).copy()
    for name, strength in plan:
        if len(f) == 0:
            break
        v, f = ALL[name](v, f, rng, float(strength))
    return v, f


def random_plan(rng: np.random.Generator, max_steps: int = 4, p_extreme: float = 0.03) -> list[tuple[str, float]]:
    """1–``max_steps`` mutations with random strengths; rarely one of the extremes."""
    names = list(MUTATIONS)
    plan = [(names[rng.integers(len(names))], float(rng.random())) for _ in range(1 + rng.integers(max_steps))]
    if rng.random() < p_extreme:
        ex = list(EXTREMES)
        plan.insert(int(rng.integers(len(plan) + 1)), (ex[rng.integers(len(ex))], 1.0))
    return plan
