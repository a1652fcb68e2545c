"""Real spherical harmonics: the basis, its coefficient layout, and rotation matrices.

Conventions (docs/CONVENTIONS.md, pinned by tests/test_sh.py):

* Real, orthonormal over the unit sphere, **no Condon–Shortley phase**.
* **Order n** means bands l = 0 .. n-1, C = n*n coefficients; index i = l*(l+1) + m.
* With theta the polar angle from +z and phi = atan2(y, x), K_l^m the usual
  normalisation and P_l^m the associated Legendre function without (-1)^m:
  y_lm = sqrt(2) K P_l^m(cos theta) cos(m phi) for m > 0, sqrt(2) K P_l^|m| sin(|m| phi)
  for m < 0, K P_l^0 for m = 0. Evaluated on the world-frame unit vector (x, y, z), so
  bands 0-2 are the Ramamoorthi–Hanrahan / three.js polynomials (y1-1 = 0.488603 y, ...).

The basis is evaluated in Cartesian form with the fully normalised associated-Legendre
recurrence (stable to high order; no factorials, no division by sin theta):
(x + i y)^m = sin^m(theta) e^{i m phi} gives the azimuthal part, and the normalised
polynomial part Q_l^m(z) = K_l^m P_l^m(z) / sin^m(theta) obeys
Q_m^m = Q_{m-1}^{m-1} sqrt((2m+1)/(2m)), Q_{m+1}^m = sqrt(2m+3) z Q_m^m,
Q_l^m = a_lm (z Q_{l-1}^m - b_lm Q_{l-2}^m).

Rotation matrices follow Ivanic & Ruedenberg (J. Phys. Chem. 1996, 100, 6342; erratum
1998, 102, 9099): band 1 is the 3x3 rotation in (y, z, x) order and band l is built from
band l-1 by a three-term recursion. D(R) is block diagonal and orthogonal, and D @ c are
the coefficients of w -> f(R^-1 w) when c are those of f (f rotated by R).
"""

import math

import numpy as np
from numba import prange

from prt._jit import jit, pjit
from prt.errors import PrtError

#: Highest order accepted by the public functions. The recurrence itself is stable far
#: beyond this; the limit exists to catch absurd requests (C = order**2 per direction).
MAX_ORDER = 64

_SQRT2 = math.sqrt(2.0)
_Y00 = 0.5 / math.sqrt(math.pi)


# --------------------------------------------------------------------------- layout


def n_coeffs(order: int) -> int:
    """Number of coefficients C = order**2 of bands l = 0 .. order-1."""
    return int(order) * int(order)


def index(l: int, m: int) -> int:
    """Flat index i = l*(l+1) + m of coefficient (l, m); requires |m| <= l."""
    if l < 0 or abs(m) > l:
        raise PrtError(f"SH index needs l >= 0 and |m| <= l, got l={l}, m={m}")
    return l * (l + 1) + m


def lm(order: int):
    """Band and order of every coefficient.

    Returns
    -------
    l, m : (C,) int64 arrays with ``index(l[i], m[i]) == i``.
    """
    order = check_order(order)
    i = np.arange(order * order)
    l = np.floor(np.sqrt(i)).astype(np.int64)
    return l, i - l * (l + 1)


def order_of(n_coeff: int) -> int:
    """The order n with n*n == n_coeff; PrtError when n_coeff is not a perfect square."""
    n = math.isqrt(int(n_coeff))
    if n * n != n_coeff or n < 1:
        raise PrtError(f"{n_coeff} is not a valid SH coefficient count (must be order**2)")
    return n


def check_order(order, name: str = "order") -> int:
    """Validate an SH order (1 .. MAX_ORDER) and return it as int."""
    try:
        o = int(order)
    except (TypeError, ValueError):
        raise PrtError(f"{name} must be an integer, got {order!r}") from None
    if o != order or not (1 <= o <= MAX_ORDER):
        raise PrtError(f"{name} must be an integer in 1..{MAX_ORDER}, got {order!r}")
    return o


# --------------------------------------------------------------------------- basis


def _recurrence_tables(n):
    """Constants of the normalised Legendre recurrence, tabulated once for l, m < n.

    numba freezes module-level arrays into compiled kernels as constants, so the
    per-sample kernel does no square roots.
    """
    l = np.arange(n, dtype=np.float64)[:, None]
    m = np.arange(n, dtype=np.float64)[None, :]
    with np.errstate(divide="ignore", invalid="ignore"):
        a = np.sqrt((4 * l * l - 1) / (l * l - m * m))
        b = np.sqrt(((l - 1) ** 2 - m * m) / (4 * (l - 1) ** 2 - 1))
    valid = l >= m + 2  # where the three-term recurrence is used
    a = np.where(valid, a, 0.0)
    b = np.where(valid, b, 0.0)
    k = np.arange(n, dtype=np.float64)
    with np.errstate(divide="ignore"):
        qmm_ratio = np.where(k > 0, np.sqrt((2 * k + 1) / np.maximum(2 * k, 1)), 1.0)
    return a, b, qmm_ratio, np.sqrt(2 * k + 3)


_REC_A, _REC_B, _QMM_RATIO, _SQRT_2M3 = _recurrence_tables(MAX_ORDER + 1)


@jit
def eval_into(x, y, z, order, out):
    """Write the C = order**2 basis values at unit vector (x, y, z) into ``out[:C]``.

    A numba kernel, callable from other kernels once per sample. ``out`` is a 1-D float
    array of length >= order**2; ordering i = l*(l+1) + m. No validation: the caller
    passes a unit vector and a valid order (<= MAX_ORDER).
    """
    q_mm = _Y00  # Q_m^m, updated as m grows
    c_m = 1.0  # Re (x + iy)^m
    s_m = 0.0  # Im (x + iy)^m
    for m in range(order):
        if m > 0:
            q_mm = q_mm * _QMM_RATIO[m]
            c_new = x * c_m - y * s_m
            s_m = x * s_m + y * c_m
            c_m = c_new
        # walk up the column l = m, m+1, ... with Q_l^m = a (z Q_{l-1}^m - b Q_{l-2}^m)
        q_prev2 = q_mm
        q = q_mm
        for l in range(m, order):
            if l == m + 1:
                q = _SQRT_2M3[m] * z * q_mm
            elif l > m + 1:
                q_new = _REC_A[l, m] * (z * q - _REC_B[l, m] * q_prev2)
                q_prev2 = q
                q = q_new
            if l == m + 1:
                q_prev2 = q_mm
            base = l * (l + 1)
            if m == 0:
                out[base] = q
            else:
                out[base + m] = _SQRT2 * q * c_m
                out[base - m] = _SQRT2 * q * s_m


@pjit
def _evaluate_kernel(dirs, order, out):
    for k in prange(dirs.shape[0]):
        eval_into(dirs[k, 0], dirs[k, 1], dirs[k, 2], order, out[k])


@jit
def _evaluate_serial(dirs, order, out):
    for k in range(dirs.shape[0]):
        eval_into(dirs[k, 0], dirs[k, 1], dirs[k, 2], order, out[k])


#: Below this many directions ``evaluate`` runs serially: waking the parallel pool costs
#: more than the work (milliseconds on a loaded machine, against ~0.2 us per direction).
SERIAL_BELOW = 2048


def _check_dirs(directions, normalize=False):
    d = np.asarray(directions)
    if d.ndim != 2 or d.shape[1] != 3:
        raise PrtError(f"directions must have shape (N, 3), got {d.shape}")
    if not np.issubdtype(d.dtype, np.floating):
        d = d.astype(np.float64)
    if not np.all(np.isfinite(d)):
        raise PrtError(f"directions contain {int(np.sum(~np.isfinite(d)))} NaN/Inf values")
    d = np.ascontiguousarray(d, dtype=np.float64)
    norms = np.linalg.norm(d, axis=1)
    if normalize:
        if np.any(norms == 0.0):
            raise PrtError(f"{int(np.sum(norms == 0))} directions are zero vectors")
        d = d / norms[:, None]
    elif d.shape[0] and np.max(np.abs(norms - 1.0)) > 1e-5:
        bad = int(np.sum(np.abs(norms - 1.0) > 1e-5))
        raise PrtError(f"{bad} directions are not unit vectors (|norm - 1| > 1e-5); "
                       "normalize them or pass normalize=True")
    return d


def evaluate(directions, order, dtype=np.float64, normalize=False):
    """Evaluate the real SH basis at unit vectors.

    Parameters
    ----------
    directions : (N, 3) array_like of float
        World-frame unit vectors (x, y, z).
    order : int
        SH order n (bands 0 .. n-1), 1 <= n <= MAX_ORDER.
    dtype : numpy dtype, optional
        float64 (default) or float32 for the result; evaluation is always in float64.
    normalize : bool
        Normalize the input instead of requiring unit length.

    Returns
    -------
    (N, C) ndarray, C = order**2, ordered i = l*(l+1) + m.
    """
    order = check_order(order)
    dtype = np.dtype(dtype)
    if dtype not in (np.float32, np.float64):
        raise PrtError(f"dtype must be float32 or float64, got {dtype}")
    d = _check_dirs(directions, normalize)
    out = np.empty((d.shape[0], order * order), dtype=np.float64)
    if d.shape[0] >= SERIAL_BELOW:
        _evaluate_kernel(d, order, out)
    elif d.shape[0]:
        _evaluate_serial(d, order, out)
    return out.astype(dtype, copy=False)


# --------------------------------------------------------------------------- rotation


@jit
def _ir_p(i, a, b, l, r1, prev, lp):
    """Ivanic–Ruedenberg helper P. r1: band-1 block (3x3, index m+1); prev: band l-1
    block ((2l-1)x(2l-1), index m + l - 1)."""
    ri1 = r1[i + 1, 2]
    rim1 = r1[i + 1, 0]
    ri0 = r1[i + 1, 1]
    if b == l:
        return ri1 * prev[a + lp, 2 * lp] - rim1 * prev[a + lp, 0]
    if b == -l:
        return ri1 * prev[a + lp, 0] + rim1 * prev[a + lp, 2 * lp]
    return ri0 * prev[a + lp, b + lp]


@jit
def _rotation_kernel(R, order, out):
    """Fill the (C, C) block-diagonal SH rotation matrix for the 3x3 rotation R."""
    out[:, :] = 0.0
    out[0, 0] = 1.0
    if order == 1:
        return
    # band 1 in (y, z, x) order: D1[i, j] = R[p_i, p_j]
    p = (1, 2, 0)
    r1 = np.empty((3, 3))
    for i in range(3):
        for j in range(3):
            r1[i, j] = R[p[i], p[j]]
            out[1 + i, 1 + j] = r1[i, j]
    prev = r1.copy()
    for l in range(2, order):
        lp = l - 1
        cur = np.empty((2 * l + 1, 2 * l + 1))
        for m in range(-l, l + 1):
            am = abs(m)
            d = 1.0 if m == 0 else 0.0
            for n in range(-l, l + 1):
                if abs(n) < l:
                    denom = (l + n) * (l - n)
                else:
                    denom = (2 * l) * (2 * l - 1)
                u = math.sqrt((l + m) * (l - m) / denom)
                v = 0.5 * math.sqrt((1.0 + d) * (l + am - 1.0) * (l + am) / denom) * (1.0 - 2.0 * d)
                w = -0.5 * math.sqrt((l - am - 1.0) * (l - am) / denom) * (1.0 - d)
                val = 0.0
                if u != 0.0:
                    val += u * _ir_p(0, m, n, l, r1, prev, lp)
                if v != 0.0:
                    if m == 0:
                        vv = _ir_p(1, 1, n, l, r1, prev, lp) + _ir_p(-1, -1, n, l, r1, prev, lp)
                    elif m > 0:
                        d1 = 1.0 if m == 1 else 0.0
                        vv = (_ir_p(1, m - 1, n, l, r1, prev, lp) * math.sqrt(1.0 + d1)
                              - _ir_p(-1, -m + 1, n, l, r1, prev, lp) * (1.0 - d1))
                    else:
                        d1 = 1.0 if m == -1 else 0.0
                        vv = (_ir_p(1, m + 1, n, l, r1, prev, lp) * (1.0 - d1)
                              + _ir_p(-1, -m - 1, n, l, r1, prev, lp) * math.sqrt(1.0 + d1))
                    val += v * vv
                if w != 0.0:
                    if m > 0:
                        ww = _ir_p(1, m + 1, n, l, r1, prev, lp) + _ir_p(-1, -m - 1, n, l, r1, prev, lp)
                    else:
                        ww = _ir_p(1, m - 1, n, l, r1, prev, lp) - _ir_p(-1, -m + 1, n, l, r1, prev, lp)
                    val += w * ww
                cur[m + l, n + l] = val
        base = l * l
        for i in range(2 * l + 1):
            for j in range(2 * l + 1):
                out[base + i, base + j] = cur[i, j]
        prev = cur


def rotation_matrix(rotation, order):
    """Block-diagonal SH rotation matrix D(R) of shape (C, C), C = order**2.

    Parameters
    ----------
    rotation : (4,) unit quaternion (w, x, y, z) or (3, 3) rotation matrix
        The rotation R (right-handed, world frame).
    order : int
        SH order n.

    Returns
    -------
    (C, C) float64. If c are the coefficients of f, D @ c are the coefficients of the
    rotated function w -> f(R^-1 w): a bright spot toward d moves toward R d. D is
    orthogonal, block diagonal (one (2l+1)-block per band) and D(R1 R2) = D(R1) D(R2).
    """
    from prt.rotation import as_matrix

    order = check_order(order)
    R = np.ascontiguousarray(as_matrix(rotation), dtype=np.float64)
    out = np.empty((order * order, order * order))
    _rotation_kernel(R, order, out)
    return out


def rotate(coeffs, rotation):
    """Rotate SH coefficients: the coefficients of w -> f(R^-1 w).

    Parameters
    ----------
    coeffs : (C, ...) array_like
        Coefficients along the first axis (e.g. (C,) or (C, 3) RGB).
    rotation : (4,) quaternion (w, x, y, z) or (3, 3) matrix

    Returns
    -------
    ndarray of the same shape, float64.
    """
    c = np.asarray(coeffs, dtype=np.float64)
    if c.ndim < 1:
        raise PrtError("coefficients must have at least one axis")
    order = order_of(c.shape[0])
    D = rotation_matrix(rotation, order)
    out = np.empty_like(c)
    # Apply band by band: D is block diagonal, so this is O(sum (2l+1)^2), not O(C^2).
    for l in range(order):
        s = slice(l * l, (l + 1) * (l + 1))
        out[s] = np.tensordot(D[s, s], c[s], axes=1)
    return out
