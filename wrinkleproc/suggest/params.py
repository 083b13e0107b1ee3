"""Parameters read on a traced line (pass 5): width, depth, A and B, confidence.

* width_mm = ``width_per_sigma`` x best scale x mm/px (sub-scale parabola in log sigma);
* depth_mm = ``depth_gain`` x contrast x width_mm: under a directional light the contrast
  follows the wall slope, about D/W (an estimate of scale, calibrated on renders);
* A and B by a least-squares grid fit of the corrected depth-attenuation function
  (method.md §2, Erratum 1) to the contrast profile along the line;
* confidence in [0, 1]: response above the region's noise floor x length x agreement
  with the orientation prior x how well the cross-profile fits one furrow.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from wrinkleproc.suggest.lines import sample
from wrinkleproc.suggest.valley import ValleyMaps


@dataclass(frozen=True)
class Estimate:
    """What a line says about its wrinkle: sigma_px (best Hessian scale), width_px and width_mm,
    depth_mm, A, B (percent of L), rms (relative rms of the A/B fit), contrast (0.8
    quantile of the response along the line), confidence (0..1)."""

    sigma_px: float
    width_px: float
    width_mm: float
    depth_mm: float
    A: float
    B: float
    rms: float
    contrast: float
    confidence: float


def daf_profile(t: np.ndarray, A: float, B: float) -> np.ndarray:
    """Depth attenuation D(l')/d0 (method.md §2, corrected) at normalised arc length
    t in [0, 1] (0 = first point).  A, B in percent, 0 <= A <= B <= 100."""
    t = np.asarray(t, float)
    a, b = A / 100.0, B / 100.0
    out = np.ones_like(t)
    lo = t < a
    if a > 0:
        out[lo] = np.cos(0.5 * np.pi * (t[lo] - a) / a)
    hi = t > b
    if b < 1:
        out[hi] = np.cos(0.5 * np.pi * (t[hi] - b) / (1 - b))
    return out


def fit_ab(profile: np.ndarray, step: float = 2.5) -> tuple[float, float, float]:
    """Least-squares fit of ``d0 * daf_profile(t, A, B)`` to a contrast profile sampled
    uniformly along a line (first sample = first point).  Returns (A, B, relative rms)."""
    y = np.asarray(profile, float)
    n = len(y)
    if n < 4 or not np.any(y > 0):
        return 20.0, 80.0, 1.0
    t = np.linspace(0.0, 1.0, n)
    vals = np.arange(0.0, 100.0 + 1e-9, step)
    A, B = np.meshgrid(vals, vals, indexing="ij")
    ok = A <= B
    A, B = A[ok], B[ok]
    a, b = A[:, None] / 100.0, B[:, None] / 100.0
    T = t[None, :]
    with np.errstate(divide="ignore", invalid="ignore"):
        f_lo = np.where(a > 0, np.cos(0.5 * np.pi * (T - a) / np.where(a > 0, a, 1.0)), 1.0)
        f_hi = np.where(b < 1, np.cos(0.5 * np.pi * (T - b) / np.where(b < 1, 1 - b, 1.0)), 1.0)
    F = np.where(T < a, f_lo, np.where(T > b, f_hi, 1.0))  # (m, n)
    ff = np.einsum("ij,ij->i", F, F)
    fy = F @ y
    res = float(y @ y) - fy ** 2 / ff
    k = int(np.argmin(res))
    rms = math.sqrt(max(res[k], 0.0) / n) / max(float(np.abs(y).mean()), 1e-12)
    return float(A[k]), float(B[k]), rms



def best_sigma(maps: ValleyMaps, p: np.ndarray) -> float:
    """Median best Hessian scale (px) along ``p`` over its stronger 70 %, refined between
    scales by a parabola in log sigma."""
    sig = np.asarray(maps.sigmas)
    prof = sample(maps.R, p)
    k_best = np.clip(np.round(sample(maps.best.astype(float), p)).astype(int), 0, len(sig) - 1)
    lsig = np.log(sig)
    s_est = np.exp(lsig[k_best])
    if len(sig) >= 3:
        kk = np.clip(k_best, 1, len(sig) - 2)
        ym = np.array([sample(maps.Rs[i], p) for i in range(len(sig))])  # (n, k)
        idx = np.arange(len(p))
        a_, b_, c_ = ym[kk - 1, idx], ym[kk, idx], ym[kk + 1, idx]
        den = a_ - 2 * b_ + c_
        dlt = np.where(den < 0, 0.5 * (a_ - c_) / np.where(den < 0, den, -1.0), 0.0)
        dlt = np.clip(dlt, -1, 1)
        step_l = (lsig[-1] - lsig[0]) / (len(sig) - 1)
        inner = (k_best >= 1) & (k_best <= len(sig) - 2)
        s_est = np.where(inner, np.exp(lsig[kk] + dlt * step_l), s_est)
    strong = prof >= np.quantile(prof, 0.3)
    return float(np.median(s_est[strong]))


def estimate(maps: ValleyMaps, p: np.ndarray, *, mm_per_px: float, length_px: float, min_len_px: float,
             orient: float, noise_median: float, high: float, cfg: dict, furrow: float = 1.0) -> Estimate:
    """Parameters of the wrinkle on the dark line ``p`` (crop px, drawing order);
    ``furrow`` in [0, 1]: how well its cross-profile fits one furrow (R^2 x the fraction
    of physical fits, :class:`~wrinkleproc.suggest.profile.CrossProfile.quality`)."""
    prof = sample(maps.R, p)
    sigma_px = best_sigma(maps, p)
    width_px = float(cfg["width_per_sigma"]) * sigma_px
    width_mm = width_px * mm_per_px
    contrast = float(np.quantile(prof, 0.8))
    depth_mm = float(cfg["depth_gain"]) * contrast * width_mm
    A, B, rms = fit_ab(np.convolve(prof, np.ones(5) / 5, mode="same"))
    snr = (contrast - noise_median) / max(high - noise_median, 1e-9)
    c_resp = 1.0 - math.exp(-max(snr, 0.0) / 1.5)
    c_len = 1.0 - math.exp(-length_px / (2.0 * min_len_px))
    c_fit = 0.4 + 0.6 * float(np.clip(furrow, 0.0, 1.0))
    conf = float(np.clip(c_resp * (0.5 + 0.5 * c_len) * (0.4 + 0.6 * orient) * c_fit, 0.0, 1.0))
    return Estimate(sigma_px, width_px, width_mm, depth_mm, A, B, rms, contrast, conf)
