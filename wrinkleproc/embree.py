"""Embree scenes straight from numpy arrays (thin-wall thickening's rays, issue 12).

embreex's ``TriangleMesh`` copies a mesh into Embree one element at a time through Python
indexing: 0.7 s for a 1M-triangle head on an idle core, 1.5-2.5 s when the machine is
shared, more than Embree then needs to build its BVH and cast every ray of the stage.
:class:`Scene` hands Embree the arrays themselves instead (``rtcSetSharedGeometryBuffer``,
through ctypes on the ``libembree4`` that the embreex wheel ships and has loaded) and casts
the rays sixteen at a time (``rtcIntersect16``; ctypes lets go of the GIL in each call), on two
threads when the rays are costly enough for a second thread to pay (each call hands the GIL
over: a preview's primary rays cast faster on one; ``benchmarks/bench_rays.py``).
Same library, same scene flags (robust) and the same float32 input as embreex, so the same
first hit per ray (tests/test_printprep.py compares the two on a real head).  Where that
library cannot be found (another platform's wheel layout), :class:`Scene` is embreex's own
scene, as before.

:func:`intersector` gives a mesh trimesh's Embree intersector over such a scene
(:class:`Intersector`: the same queries, the same scaling, the same hits), so the rays of the
alignment, the inspection, the relief, the layout and the previews no longer pay embreex's
copy either (3 s a scene at 1.4M faces on a shared core; the 1M head built five).
"""

from __future__ import annotations

import ctypes
import glob
import os
import threading
import time

import embreex
import numpy as np
import trimesh
from embreex import rtcore_scene
from embreex.mesh_construction import TriangleMesh
from trimesh import caching
from trimesh.ray.ray_pyembree import RayMeshIntersector

# Embree 4 constants (include/embree4/rtcore_*.h)
_SCENE_FLAG_ROBUST = 1 << 2  # embreex's scenes are robust
_GEOMETRY_TYPE_TRIANGLE = 0
_BUFFER_TYPE_INDEX, _BUFFER_TYPE_VERTEX = 0, 1
_FORMAT_UINT3, _FORMAT_FLOAT3 = 0x5003, 0x9003
_INVALID = 0xFFFFFFFF
# RTCRayHit16, in rows of 16 four-byte lanes: org_x..z, tnear, dir_x..z, time, tfar, mask, id,
# flags, then Ng_x..z, u, v, primID, geomID, instID[1] (and instPrimID in some builds)
_ROW = {"org": 0, "dir": 4, "tfar": 8, "mask": 9, "u": 15, "v": 16, "primID": 17, "geomID": 18, "instID": 19}
_PACKET_ROWS = 22  # 21 used at most, one spare: 1,408 bytes, a multiple of the 64-byte alignment
_THREADS = max(1, min(2, os.cpu_count() or 1))
_CHUNK_RAYS = 1 << 16  # rays a packet buffer holds (5.8 MB)
#: rays cast first, on the calling thread, to time them; the rest on two threads only when they took
#: at least _TWO_THREADS_US a ray (one thread is faster below ~0.4 us: benchmarks/bench_rays.py)
_PROBE_RAYS, _TWO_THREADS_US = 8192, 0.4

_lib_state: dict = {}


def _lib():
    """The libembree4 embreex links (ctypes), its functions declared; None if not found."""
    if "lib" in _lib_state:
        return _lib_state["lib"]
    lib = None
    folder = os.path.join(os.path.dirname(embreex.__file__), os.pardir, "embreex.libs")
    paths = sorted(glob.glob(os.path.join(folder, "libembree4*")))
    vp, u32, size = ctypes.c_void_p, ctypes.c_uint, ctypes.c_size_t
    signatures = {
        "rtcNewDevice": (vp, [ctypes.c_char_p]), "rtcReleaseDevice": (None, [vp]),
        "rtcGetDeviceError": (ctypes.c_int, [vp]),
        "rtcNewScene": (vp, [vp]), "rtcSetSceneFlags": (None, [vp, ctypes.c_int]),
        "rtcCommitScene": (None, [vp]), "rtcReleaseScene": (None, [vp]),
        "rtcNewGeometry": (vp, [vp, ctypes.c_int]),
        "rtcSetSharedGeometryBuffer": (None, [vp, ctypes.c_int, u32, ctypes.c_int, vp, size, size, size]),
        "rtcCommitGeometry": (None, [vp]), "rtcAttachGeometry": (u32, [vp, vp]), "rtcReleaseGeometry": (None, [vp]),
        "rtcIntersect16": (None, [vp, vp, vp, vp]),
    }
    if paths:
        try:
            lib = ctypes.CDLL(paths[0])
            for name, (res, args) in signatures.items():
                fn = getattr(lib, name)
                fn.restype, fn.argtypes = res, args
        except (OSError, AttributeError):
            lib = None
    _lib_state["lib"] = lib
    return lib


def _aligned(shape: tuple, dtype, align: int = 64) -> np.ndarray:
    """A zeroed C-contiguous array whose data starts on an ``align``-byte boundary."""
    dtype = np.dtype(dtype)
    nbytes = int(np.prod(shape)) * dtype.itemsize
    raw = np.zeros(nbytes + align, dtype=np.uint8)
    start = (-raw.ctypes.data) % align
    return raw[start:start + nbytes].view(dtype).reshape(shape)


class Scene:
    """An Embree scene of float32 vertices (n, 3) and faces (m, 3), built once; the
    arrays given to Embree are kept with it.  ``embreex=True``: embreex's own scene."""

    def __init__(self, vertices: np.ndarray, faces: np.ndarray, *, embreex: bool = False):
        v = np.ascontiguousarray(vertices, dtype=np.float32)
        f = np.asarray(faces)
        self._lib = None if embreex else _lib()
        self._scene = self._device = None
        if self._lib is None:
            self._embreex = rtcore_scene.EmbreeScene()
            TriangleMesh(scene=self._embreex, vertices=v, indices=f.astype(np.int32))
            return
        lib = self._lib
        # vertices in rows of four floats (Embree reads the last one with a 16-byte load)
        self._vb = np.zeros((len(v) + 1, 4), dtype=np.float32)
        self._vb[:-1, :3] = v
        self._ib = np.ascontiguousarray(f, dtype=np.uint32)
        self._device = lib.rtcNewDevice(None)
        self._scene = lib.rtcNewScene(self._device)
        lib.rtcSetSceneFlags(self._scene, _SCENE_FLAG_ROBUST)
        geom = lib.rtcNewGeometry(self._device, _GEOMETRY_TYPE_TRIANGLE)
        lib.rtcSetSharedGeometryBuffer(geom, _BUFFER_TYPE_VERTEX, 0, _FORMAT_FLOAT3, self._vb.ctypes.data, 0, 16,
                                       len(v))
        lib.rtcSetSharedGeometryBuffer(geom, _BUFFER_TYPE_INDEX, 0, _FORMAT_UINT3, self._ib.ctypes.data, 0, 12,
                                       len(self._ib))
        lib.rtcCommitGeometry(geom)
        lib.rtcAttachGeometry(self._scene, geom)
        lib.rtcReleaseGeometry(geom)
        lib.rtcCommitScene(self._scene)  # the BVH (Embree's own threads)
        err = lib.rtcGetDeviceError(self._device)
        if err:
            raise RuntimeError(f"Embree error {err} building a scene of {len(f)} triangles")

    def first_hit(self, origins: np.ndarray, directions: np.ndarray) -> np.ndarray:
        """Index of the first face each ray hits (n,) int64, -1 for a miss (float32 rays;
        embreex's ``run``: tnear 0, tfar 1e37, every mask bit)."""
        return self.cast(origins, directions)[0]

    def cast(self, origins: np.ndarray, directions: np.ndarray,
             far: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """First hit of each ray within ``far`` (n,) (default 1e37): (face (n,) int64, -1 for
        a miss; the distance along the ray (n,) float32, ``far`` for a miss), as embreex's
        ``run(..., dists=far, output=1)`` gives ``primID`` and ``tfar``."""
        prim, tfar, _, _ = self.cast_uv(origins, directions, far)
        return prim, tfar

    def cast_uv(self, origins: np.ndarray, directions: np.ndarray, far: np.ndarray | None = None
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """:meth:`cast` and the hit's barycentric (u, v) (n,) float32 each, zero for a miss
        (embreex's ``output=1`` ``u`` and ``v``)."""
        o = np.ascontiguousarray(origins, dtype=np.float32)
        d = np.ascontiguousarray(directions, dtype=np.float32)
        n = len(o)
        tf = (np.full(n, 1e37, dtype=np.float32) if far is None
              else np.ascontiguousarray(far, dtype=np.float32).reshape(n))
        if self._lib is None:
            res = self._embreex.run(o, d, dists=tf.copy(), output=1)
            prim = res["primID"].astype(np.int64)
            hit = prim >= 0
            return (prim, np.asarray(res["tfar"], dtype=np.float32),
                    np.where(hit, res["u"], 0).astype(np.float32), np.where(hit, res["v"], 0).astype(np.float32))
        if n == 0:
            z = np.zeros(0, dtype=np.float32)
            return np.zeros(0, dtype=np.int64), z, z, z
        prim = np.empty(n, dtype=np.int64)
        tfar, u, v = (np.empty(n, dtype=np.float32) for _ in range(3))

        def run(part: list[tuple[int, int]]) -> None:
            for a, b in part:  # packet buffers a chunk at a time: 88 bytes a ray, never the whole cast
                prim[a:b], tfar[a:b], u[a:b], v[a:b] = self._packets(o[a:b], d[a:b], tf[a:b])

        # a second thread pays only for costly rays: each packet call hands the GIL over, and waking
        # the other thread costs more than a packet of cheap rays (on the 1M head: a preview's primary
        # rays 0.20 us a ray on one thread, 0.27 on two; inward thickness rays 6.3 -> 3.5; edge rays
        # 1.2 -> 0.7).  The first rays, cast on this thread, tell which: the same hits either way
        probe = min(n, _PROBE_RAYS)
        t0 = time.perf_counter()
        run([(0, probe)])
        cheap = (time.perf_counter() - t0) < _TWO_THREADS_US * 1e-6 * probe
        chunks = [(c, min(c + _CHUNK_RAYS, n)) for c in range(probe, n, _CHUNK_RAYS)]
        parts = 1 if cheap or len(chunks) < 2 else min(_THREADS, len(chunks))
        if parts == 1:
            run(chunks)
        else:
            workers = [threading.Thread(target=run, args=(chunks[j::parts],)) for j in range(parts)]
            for w in workers:
                w.start()
            for w in workers:
                w.join()
        return prim, tfar, u, v

    def _packets(self, o: np.ndarray, d: np.ndarray, tf: np.ndarray
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """One chunk of rays through ``rtcIntersect16``, sixteen lanes a call (ctypes lets go of
        the GIL in each call): (face or -1, tfar, u, v) as :meth:`cast_uv`."""
        n = len(o)
        k = -(-n // 16)  # packets
        P = _aligned((k, _PACKET_ROWS, 16), np.float32)
        lanes = np.zeros(16 * k, dtype=np.float32)
        for row, x in ((_ROW["org"], o), (_ROW["dir"], d)):
            for ax in range(3):
                lanes[:n] = x[:, ax]
                P[:, row + ax] = lanes.reshape(k, 16)
        lanes[:n] = tf
        lanes[n:] = np.float32(1e37)
        P[:, _ROW["tfar"]] = lanes.reshape(k, 16)
        U = P.view(np.uint32)
        U[:, _ROW["mask"]] = _INVALID
        U[:, _ROW["primID"]:_ROW["instID"] + 1] = _INVALID
        valid = _aligned((k, 16), np.int32)
        valid.reshape(-1)[:n] = -1  # the last packet's spare lanes stay off
        lib, scene = self._lib, self._scene
        vbase, pbase, step = valid.ctypes.data, P.ctypes.data, P[0].nbytes
        for i in range(k):
            lib.rtcIntersect16(vbase + 64 * i, scene, pbase + step * i, None)
        prim = U[:, _ROW["primID"]].ravel()[:n].astype(np.int64)
        miss = prim == _INVALID
        prim[miss] = -1
        u, v = (np.where(miss, 0, P[:, _ROW[r]].ravel()[:n]) for r in ("u", "v"))
        return prim, P[:, _ROW["tfar"]].ravel()[:n], u, v

    def __del__(self):
        lib = getattr(self, "_lib", None)
        if lib is not None:
            if self._scene:
                lib.rtcReleaseScene(self._scene)
            if self._device:
                lib.rtcReleaseDevice(self._device)


class ScaledScene:
    """A :class:`Scene` of a mesh in trimesh's ray coordinates, as trimesh's
    ``ray_pyembree._EmbreeWrap`` is to its intersector: the vertices less their minimum
    (``origin``) times ``scale`` in float32 (``scene``); ``run`` with the part of embreex's
    ``EmbreeScene.run`` trimesh and this package call.  Thickening's rays use it directly."""

    def __init__(self, vertices: np.ndarray, faces: np.ndarray, scale: float):
        v = np.asarray(vertices, dtype=np.float64)
        # column by column: numpy reduces the long axis of an (n, 3) array 6-10x slower (same values)
        self.origin = np.array([v[:, j].min() for j in range(v.shape[1])])
        self.scale = float(scale)
        self.scene = Scene(((v - self.origin) * self.scale).astype(np.float32), faces)

    def run(self, origins: np.ndarray, directions: np.ndarray, dists=None, output=None):
        """Rays in the mesh's coordinates: the first face hit per ray (n,) int32, -1 for a
        miss; with ``output``, embreex's dict of ``primID``, ``tfar`` (scaled units), ``u``, ``v``."""
        o = (np.array(origins, dtype=np.float64) - self.origin) * self.scale
        far = None if dists is None else np.broadcast_to(np.asarray(dists, dtype=np.float32), (len(o),))
        prim, tfar, u, v = self.scene.cast_uv(o, directions, far)
        if not output:
            return prim.astype(np.int32)
        return {"primID": prim.astype(np.int32), "geomID": np.where(prim >= 0, 0, -1).astype(np.int32),
                "tfar": tfar, "u": u, "v": v}


class Intersector(RayMeshIntersector):
    """trimesh's Embree intersector (every query of ``RayMeshIntersector``, the same scaling)
    over a :class:`Scene` built from the mesh's arrays instead of embreex's element copy."""

    @caching.cache_decorator
    def _scene(self):
        return ScaledScene(self.mesh.vertices, self.mesh.faces, self._scale)

    def __copy__(self, *args):
        return Intersector(geometry=self.mesh, scale_to_box=self._scale_to_box)


def intersector(mesh: trimesh.Trimesh) -> Intersector:
    """The mesh's Embree ray intersector, kept on the mesh as ``mesh.ray`` (trimesh's own
    attribute for it), so everything casting rays at the same mesh object shares one scene:
    the pipeline builds the final mesh's before the inspection's budget forks (the child
    inherits it), and the report's previews, close-ups and cross-sections use it again."""
    if not isinstance(mesh.ray, Intersector):
        mesh.ray = Intersector(mesh)
    return mesh.ray
