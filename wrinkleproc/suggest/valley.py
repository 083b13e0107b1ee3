"""The multi-scale valley filter (pass 2): dark-line response, its direction and scale.

The grey level is divided by its local mean (relative contrast: shading cancels), then
scikit-image's ``hessian_matrix`` runs at scales matched to wrinkle widths.  For a dark
line the eigenvalue ``l1`` across it is large and positive and ``l2`` along it small; the
response is ``sigma^2 * l1 * exp(-(l2/l1)^2 / 2 beta^2)`` (Sato's magnitude, Frangi's blob
suppression), maximised over scales.  ``method: sato|frangi`` use scikit-image's own
filters for the magnitude instead (direction still from the Hessian).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.ndimage import gaussian_filter
from skimage.feature import hessian_matrix
from skimage.filters import frangi, sato


@dataclass(frozen=True)
class ValleyMaps:
    """Filter output on one image (all (h, w) unless said).

    rel : relative contrast (grey / local mean); R : best dark-line response (>= 0,
    relative-contrast units); theta : line direction (radians, x right, y down) at the
    best scale; best : index of the best scale (int); Rs : (n_scales, h, w) response per
    scale; bright : the same filter's bright-line response, max over scales; sigmas : the
    scales (px).
    """

    rel: np.ndarray
    R: np.ndarray
    theta: np.ndarray
    best: np.ndarray
    Rs: np.ndarray
    bright: np.ndarray
    sigmas: tuple[float, ...]
    thetas: np.ndarray | None = None  # (n_scales, h, w) line direction per scale

    def upto(self, max_sigma: float) -> ValleyMaps:
        """The same maps over the scales up to ``max_sigma`` px only (at least the finest):
        a region whose wrinkles are narrow (crow's feet) is not searched at the scales of
        broad shading (the orbit, a cheek turning away from the light)."""
        n = max(1, int(np.sum(np.asarray(self.sigmas) <= max_sigma + 1e-9)))
        if n >= len(self.sigmas) or self.thetas is None:
            return self
        Rs = self.Rs[:n]
        best = np.argmax(Rs, axis=0)
        R = np.take_along_axis(Rs, best[None], 0)[0]
        theta = np.take_along_axis(self.thetas[:n], best[None], 0)[0]
        return ValleyMaps(self.rel, R, theta, best, Rs, self.bright, self.sigmas[:n], self.thetas[:n])


def to_gray(photo_rgb: np.ndarray) -> np.ndarray:
    """(h, w, 3) uint8 (or (h, w)) -> (h, w) float64 luminance in [0, 1]."""
    img = np.asarray(photo_rgb)
    if img.ndim == 2:
        g = img.astype(np.float64)
    else:
        g = img[..., :3].astype(np.float64) @ np.array([0.299, 0.587, 0.114])
    return g / 255.0 if img.dtype == np.uint8 else g


def relative_contrast(gray: np.ndarray, flatten_px: float) -> np.ndarray:
    """Grey level divided by its Gaussian local mean (sigma ``flatten_px``)."""
    mean = gaussian_filter(gray, flatten_px, mode="nearest")
    return gray / np.maximum(mean, 1e-3)


def valley_response(gray: np.ndarray, sigmas: list[float], *, beta: float = 0.5, flatten_px: float = 20.0,
                    method: str = "hessian") -> ValleyMaps:
    """Multi-scale dark-line response of ``gray`` ((h, w) float64) at Hessian scales ``sigmas`` (px)."""
    rel = relative_contrast(gray, flatten_px)
    n = len(sigmas)
    Rs = np.zeros((n,) + gray.shape)
    Rb = np.zeros((n,) + gray.shape)
    thetas = np.zeros((n,) + gray.shape)
    for i, s in enumerate(sigmas):
        Hrr, Hrc, Hcc = hessian_matrix(rel, sigma=float(s), mode="nearest", order="rc",
                                       use_gaussian_derivatives=False)
        Hrr, Hrc, Hcc = (h * s * s for h in (Hrr, Hrc, Hcc))
        tr2 = 0.5 * (Hrr + Hcc)
        disc = np.sqrt(0.25 * (Hrr - Hcc) ** 2 + Hrc ** 2)
        l1, l2 = tr2 + disc, tr2 - disc  # l1 >= l2
        # max-curvature direction in (x, y): 0.5 atan2(2 Hxy, Hxx - Hyy); the line is perpendicular
        psi = 0.5 * np.arctan2(2 * Hrc, Hcc - Hrr)
        thetas[i] = psi + np.pi / 2
        pos = l1 > 0
        ratio = np.where(pos, l2 / np.where(pos, l1, 1.0), 0.0)
        Rs[i] = np.where(pos, l1 * np.exp(-(ratio ** 2) / (2 * beta * beta)), 0.0)
        neg = l2 < 0
        ratio_b = np.where(neg, l1 / np.where(neg, l2, -1.0), 0.0)
        Rb[i] = np.where(neg, -l2 * np.exp(-(ratio_b ** 2) / (2 * beta * beta)), 0.0)
    if method in ("sato", "frangi"):
        for i, s in enumerate(sigmas):
            if method == "sato":
                Rs[i] = sato(rel, sigmas=[float(s)], black_ridges=True, mode="reflect")
            else:
                Rs[i] = frangi(rel, sigmas=[float(s)], black_ridges=True, beta=beta, mode="reflect") * Rs[i].max()
    elif method != "hessian":
        raise ValueError(f"unknown suggest method {method!r} (hessian, sato, frangi)")
    best = np.argmax(Rs, axis=0)
    R = np.take_along_axis(Rs, best[None], 0)[0]
    theta = np.take_along_axis(thetas, best[None], 0)[0]
    return ValleyMaps(rel, R, theta, best, Rs, Rb.max(axis=0), tuple(float(s) for s in sigmas), thetas)
