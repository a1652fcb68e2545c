"""Per-band (zonal) filters of SH lighting: windows against ringing, and irradiance.

Every filter here multiplies band l of the coefficients by one number w_l, i.e. convolves
the lighting with a zonal kernel (Funk–Hecke), so it commutes with SH rotations.

Windows, for order n (bands l = 0 .. n-1) and a width W (default n), w_l = 0 for l >= W:

* ``hann``:    w_l = (1 + cos(pi l / W)) / 2
* ``lanczos``: w_l = sinc(l / W) = sin(pi l / W) / (pi l / W)
* ``heat``:    w_l = exp(-t l (l + 1)), heat flow for time t on the unit sphere (the
  Laplace–Beltrami eigenvalues are -l (l + 1)).
* ``auto``:    the smallest heat time t whose reconstruction is non-negative on a dense
  spherical Fibonacci set. Bisection is sound because heat flow obeys the minimum
  principle: the minimum of the filtered function never decreases as t grows, and for
  t -> infinity only the (non-negative) mean remains.

Irradiance: E_lm = A_l L_lm with the clamped-cosine eigenvalues A_l of prt.zonal
(Ramamoorthi & Hanrahan 2001). References: Sloan, "Stupid Spherical Harmonics Tricks"
(GDC 2008) for the windows.
"""

import math
from dataclasses import dataclass

import numpy as np

from prt import sh, zonal
from prt.errors import PrtError

KINDS = ("none", "hann", "lanczos", "heat", "auto")


@dataclass(frozen=True)
class Window:
    """A band window: ``kind``, its parameter (width W or heat time t) and weights (order,)."""

    kind: str
    param: float | None
    weights: tuple

    def as_dict(self) -> dict:
        return {"kind": self.kind, "param": self.param, "weights": list(self.weights)}


def weights(kind, order, param=None) -> np.ndarray:
    """Window weights w_l, shape (order,), for kind none/hann/lanczos/heat (see module doc)."""
    order = sh.check_order(order)
    l = np.arange(order, dtype=np.float64)
    if kind == "none":
        return np.ones(order)
    if kind in ("hann", "lanczos"):
        width = float(order if param is None else param)
        if not (math.isfinite(width) and width > 0):
            raise PrtError(f"{kind} window width must be positive, got {param!r}")
        x = l / width
        w = 0.5 * (1.0 + np.cos(math.pi * x)) if kind == "hann" else np.sinc(x)
        return np.where(x < 1.0, w, 0.0)
    if kind == "heat":
        if param is None:
            raise PrtError("the heat window needs a time t, e.g. heat:0.01")
        t = float(param)
        if not (math.isfinite(t) and t >= 0):
            raise PrtError(f"heat window time must be >= 0, got {param!r}")
        return np.exp(-t * l * (l + 1.0))
    raise PrtError(f"unknown window {kind!r}; use one of {', '.join(KINDS)}")


def convolve(coeffs, lam) -> np.ndarray:
    """Multiply band l of coeffs (C, ...) by lam[l] (order,): a zonal convolution."""
    c = np.asarray(coeffs, dtype=np.float64)
    lam = np.asarray(lam, dtype=np.float64)
    order = sh.order_of(c.shape[0])
    if lam.shape != (order,):
        raise PrtError(f"need {order} band weights for order {order}, got shape {lam.shape}")
    band = np.floor(np.sqrt(np.arange(order * order))).astype(np.int64)
    return c * lam[band].reshape((-1,) + (1,) * (c.ndim - 1))


def fibonacci_sphere(n) -> np.ndarray:
    """n nearly uniform unit vectors (N, 3) on the spherical Fibonacci lattice."""
    i = np.arange(n, dtype=np.float64) + 0.5
    z = 1.0 - 2.0 * i / n
    phi = i * math.pi * (3.0 - math.sqrt(5.0))
    s = np.sqrt(np.maximum(0.0, 1.0 - z * z))
    return np.stack([s * np.cos(phi), s * np.sin(phi), z], axis=1)


def auto_heat(coeffs, n_dirs=None, rtol=1e-3):
    """Smallest heat time t making the reconstruction non-negative on a dense set.

    Parameters
    ----------
    coeffs : (C, K) or (C,) radiance coefficients.
    n_dirs : int, optional
        Size of the test set (default max(4096, 64 C): several points per lobe of band
        n-1, whose lobes have angular size ~ pi / n).
    rtol : float
        Relative precision of t.

    Returns
    -------
    t : float, 0.0 when the unfiltered reconstruction is already non-negative.
    """
    c = np.asarray(coeffs, dtype=np.float64).reshape(np.shape(coeffs)[0], -1)
    order = sh.order_of(c.shape[0])
    if np.any(c[0] < 0):
        raise PrtError("the lighting's mean is negative: no window can make it non-negative")
    Y = sh.evaluate(fibonacci_sphere(n_dirs or max(4096, 64 * order * order)), order)
    l = np.floor(np.sqrt(np.arange(order * order)))
    lap = l * (l + 1.0)

    def ok(t):
        return (Y @ (c * np.exp(-t * lap)[:, None])).min() >= 0.0

    if ok(0.0):
        return 0.0
    hi = 1e-4
    while not ok(hi):
        hi *= 2.0
        if hi > 1e4:  # only the DC term is left long before this
            raise PrtError("could not find a non-negative heat window")
    lo = 0.0
    while hi - lo > rtol * hi:
        mid = 0.5 * (lo + hi)
        lo, hi = (lo, mid) if ok(mid) else (mid, hi)
    return hi


def parse(text):
    """(kind, param) from a command-line spec: none, hann[:W], lanczos[:W], heat:T or auto."""
    kind, _, rest = str(text).partition(":")
    if kind not in KINDS or (kind in ("none", "auto") and rest):
        raise PrtError(f"bad window {text!r}: use none, hann[:W], lanczos[:W], heat:T or auto")
    if not rest:
        return kind, None
    try:
        return kind, float(rest)
    except ValueError:
        raise PrtError(f"bad window parameter in {text!r}: expected a number") from None


def window(coeffs, kind="none", param=None):
    """Apply a window to radiance coefficients.

    Parameters
    ----------
    coeffs : (C, K) or (C,) array_like, ordered i = l*(l+1) + m.
    kind : {"none", "hann", "lanczos", "heat", "auto"}
    param : float, optional
        Width W for hann/lanczos (default order), time t for heat; unused for auto.

    Returns
    -------
    windowed : ndarray like coeffs, float64
    info : Window
        The kind, the parameter actually used (the found t for auto) and the weights.
    """
    c = np.asarray(coeffs, dtype=np.float64)
    order = sh.order_of(c.shape[0])
    if kind == "auto":
        param = auto_heat(c)  # "auto" is the heat window with the smallest safe time
        w = weights("heat", order, param)
        info = Window("auto", float(param), tuple(float(v) for v in w))
    else:
        w = weights(kind, order, param)
        if kind in ("hann", "lanczos") and param is None:
            param = float(order)
        info = Window(kind, None if param is None else float(param), tuple(float(v) for v in w))
    return convolve(c, w), info


def irradiance(coeffs) -> np.ndarray:
    """Irradiance coefficients E_lm = A_l L_lm (C, ...) from radiance coefficients.

    E(n) = sum_lm E_lm y_lm(n) is the irradiance integral of L(w) max(n . w, 0) dw at a
    surface of normal n; a diffuse albedo rho reflects radiance (rho / pi) E(n).
    """
    c = np.asarray(coeffs, dtype=np.float64)
    return convolve(c, zonal.clamped_cosine(sh.order_of(c.shape[0])))
