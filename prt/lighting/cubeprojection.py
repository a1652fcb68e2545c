"""Exact SH projection of cube maps with piecewise-constant texels.

A texel is a spherical quadrilateral bounded by four great-circle arcs (straight lines on
the face plane). Its integral of a band-l basis function (l >= 1) follows from the
divergence theorem on the sphere, with Laplace–Beltrami eigenvalue -l(l+1):

    integral over the texel of y = -1/(l(l+1)) * (sum over its edges of the integral of
    the outward normal derivative of y along the edge).

Along one great circle, with unit normal n (constant along it), the normal derivative
g(t) = n . grad y(p(t)) at p(t) = cos t u + sin t v is a trigonometric polynomial of
degree < order in t. It is computed exactly from samples: the derivative along n at each
sample point from 2 order - 1 points of the great circle through it in direction n
(trigonometric interpolation), and its Fourier coefficients from 2 order points in t
(FFT); the integral over each texel edge is then a closed form. Summed over texels, an
edge shared by two texels carries the difference of their values, so a constant map gives
zero for every l >= 1 up to rounding (the six faces' outer edges cancel pairwise).
Band 0 is the exact texel solid angle (:func:`prt.lighting.cube.face_solid_angles`)
times y_00.

All 12 (face, line direction) pairs are one configuration seen in different frames, so
the line coefficients are computed once, in a canonical frame, and each pair's edge sum
is rotated into the world (:func:`prt.sh.rotation.rotate`; an improper frame adds the
parity (-1)^l). Cost: 2 order - 1 evaluations of the basis at (N + 1) x 2 order points,
then 12 x (N + 1) x N x (2 order - 1) products per channel.
"""

import math

import numpy as np
from numpy.typing import ArrayLike

from prt.errors import PrtError
from prt.lighting.cube import FRAMES, edges, face_solid_angles
from prt.lighting.projection import BLOCK_BYTES, check_pixels
from prt.settings import check_order
from prt.sh.basis import evaluate
from prt.sh.layout import order_of
from prt.sh.rotation import rotate

_Y00 = 0.5 / math.sqrt(math.pi)


def _line_coefficients(c, P, Q, F, order):
    """Fourier coefficients (lines, 2 order - 1, C) in t of the normal derivative along
    the great circles through F + c P + s Q (one per c, s free), normal toward +P.

    Row 0 the constant, 1..L cos(k t), L+1..2L sin(k t), L = order - 1, with
    p(t) = cos t (F + c P)/rho + sin t Q, rho = sqrt(1 + c^2).
    """
    L = order - 1
    rho = np.sqrt(1.0 + c * c)[:, None]
    u = (F[None, :] + c[:, None] * P[None, :]) / rho
    n = (P[None, :] - c[:, None] * F[None, :]) / rho
    mt = 2 * L + 2
    t = 2.0 * math.pi * np.arange(mt) / mt
    p = np.cos(t)[None, :, None] * u[:, None, :] + np.sin(t)[None, :, None] * Q  # (l, mt, 3)
    ms = 2 * L + 1
    k = np.arange(1, L + 1)
    C = order * order
    g = np.zeros((c.shape[0] * mt, C))
    for j in range(1, ms):  # sigma_0 = 0 has weight 0
        sj = 2.0 * math.pi * j / ms
        # f'(0) = (2 / M) sum_j f(sigma_j) sum_k k sin(k sigma_j): exact to degree L
        w = 2.0 / ms * float(np.sum(k * np.sin(k * sj)))
        d = math.cos(sj) * p + math.sin(sj) * n[:, None, :]
        g += w * evaluate(d.reshape(-1, 3), order)
    G = np.fft.rfft(g.reshape(c.shape[0], mt, C), axis=1) / mt
    out = np.empty((c.shape[0], 2 * L + 1, C))
    out[:, 0] = G[:, 0].real
    out[:, 1:L + 1] = 2.0 * G[:, 1:L + 1].real
    out[:, L + 1:] = -2.0 * G[:, 1:L + 1].imag
    return out


def _segment_weights(c, e, order):
    """(lines, N, 2 order - 1): integrals over each texel edge, t from atan(e_k / rho) to
    atan(e_k+1 / rho), of 1, cos(k t), sin(k t) (product forms: no cancellation; the
    multiple angles by complex powers)."""
    L = order - 1
    rho = np.sqrt(1.0 + c * c)[:, None]
    te = np.arctan(e[None, :] / rho)  # (lines, N + 1)
    mid = 0.5 * (te[:, 1:] + te[:, :-1])
    hw = 0.5 * (te[:, 1:] - te[:, :-1])
    out = np.empty(mid.shape + (2 * L + 1,))
    out[..., 0] = 2.0 * hw
    if L:
        zm = np.cumprod(np.broadcast_to(np.exp(1j * mid)[..., None], mid.shape + (L,)), -1)
        zh = np.cumprod(np.broadcast_to(np.exp(1j * hw)[..., None], hw.shape + (L,)), -1)
        s = 2.0 * zh.imag / np.arange(1, L + 1)  # 2 sin(k hw) / k
        out[..., 1:L + 1] = zm.real * s
        out[..., L + 1:] = zm.imag * s
    return out


def _differences(faces, frames, start, stop):
    """(stop - start, N, F * K): per frame (its face and the axis its lines cross, 0 rows,
    1 columns), across lines ``start`` .. ``stop`` - 1 of texel edges the texel before the
    line minus the texel after it (zero off the face)."""
    n, _, K = faces[0].shape
    D = np.zeros((stop - start, n, len(frames), K))
    for k, (_, axis) in enumerate(frames):
        f = faces[k // 2] if axis == 0 else faces[k // 2].transpose(1, 0, 2)
        before = f[max(start - 1, 0):stop - 1]  # texel rows line - 1 (line >= 1)
        D[max(1 - start, 0):, :, k] += before
        after = f[start:min(stop, n)]
        D[:after.shape[0], :, k] -= after
    return D.reshape(stop - start, n, -1)


def _frames():
    """The 12 (face, line direction) frames R = [P Q F] (columns): lines of constant a
    (P = S, Q = T) and of constant b (P = T, Q = S) of each face."""
    out = []
    for F, S, T in FRAMES:
        out.append((np.stack([S, T, F], axis=1), 1))
        out.append((np.stack([T, S, F], axis=1), 0))
    return out


def _to_world(coeffs, R):
    """Coefficients of w -> f(R^-1 w) for a proper or improper (det -1) orthogonal R:
    an improper one is -R' with R' proper, and w -> -w multiplies band l by (-1)^l."""
    if np.linalg.det(R) > 0:
        return rotate(coeffs, R)
    order = order_of(coeffs.shape[0])
    sign = np.concatenate([np.full(2 * l + 1, (-1.0) ** l) for l in range(order)])
    return rotate(coeffs * sign[:, None], -R)


def project_cube(pixels: ArrayLike, order: int) -> np.ndarray:
    """Exact SH projection of a cube map with piecewise-constant texels.

    Parameters
    ----------
    pixels : (N, 6N, K) or (N, 6N) array_like
        The faces side by side in the order +X, -X, +Y, -Y, +Z, -Z, each with row 0 at
        the top, oriented as :mod:`prt.lighting.cube` defines; linear radiance.
    order : int

    Returns
    -------
    (C, K) float64 radiance coefficients (world frame), ordered i = l*(l+1) + m.
    """
    order = check_order(order)
    p = check_pixels(pixels)
    n, W, K = p.shape
    if W != 6 * n:
        raise PrtError(f"a cube strip is N x 6N, got {W}x{n}")
    C = order * order
    out = np.zeros((C, K))
    omega = face_solid_angles(n)
    faces = [np.asarray(p[:, f * n:(f + 1) * n], dtype=np.float64) for f in range(6)]
    for face in faces:
        out[0] += _Y00 * np.einsum("ij,ijk->k", omega, face)
    if order == 1:
        return out
    # Every (face, line direction) is the same configuration in its frame R = [P Q F]:
    # the line coefficients are computed once in the canonical frame (P, Q, F) = (x, y,
    # z), each frame's edge sum there, and the sums rotated into the world.
    frames = _frames()
    nf = len(frames)
    e = edges(n)
    eye = np.eye(3)
    acc = np.zeros((C, nf * K))
    per_line = 8 * (2 * order) * (2 * C + 3 * n + nf * K)
    block = max(1, BLOCK_BYTES // per_line)
    for s in range(0, n + 1, block):
        c = e[s:s + block]
        B = _line_coefficients(c, eye[0], eye[1], eye[2], order)
        D = _differences(faces, frames, s, s + c.shape[0])
        X = np.matmul(_segment_weights(c, e, order).transpose(0, 2, 1), D)
        acc += B.reshape(-1, C).T @ X.reshape(-1, nf * K)
    acc = acc.reshape(C, nf, K)
    edge: np.ndarray = sum((_to_world(acc[:, k], R) for k, (R, _) in enumerate(frames)),
                           np.zeros(()))
    for l in range(1, order):
        out[l * l:(l + 1) ** 2] = -edge[l * l:(l + 1) ** 2] / (l * (l + 1))
    return out
