"""CPCA compression of a transfer of any kind into its compressed kind
(:mod:`prt.kinds.cpca`), and of a whole transfer file's data.

A vector transfer is one set of rows (each vertex's (C,) or (C, 3) transfer flattened);
a glossy transfer two: the vector part of every vertex and the matrices of its glossy
vertices, flattened to C*C (or 3*C*C) floats, each fitted with the same K, N and seed
(K at most the glossy vertices for the matrices: a cluster per matrix is exact).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any, cast

import numpy as np
from numpy.typing import NDArray

from prt.compress import cpca
from prt.errors import ParamError, PrtError
from prt.io.transferfile import TransferData
from prt.kinds import registry
from prt.kinds.cpca import (
    CpcaGlossy,
    CpcaRows,
    compressed_kind,
    is_compressed,
    symmetric_rows,
)
from prt.kinds.glossy import GlossyKind, brdf_band_energy
from prt.kinds.vector import VectorKind
from prt.settings import relative_error
from prt.sh.layout import lm, order_of

__all__ = ["METRICS", "check", "compress", "compress_data", "radiance_scale", "row_length",
           "summary"]

#: Storage types the weights may have.
WEIGHT_TYPES = ("float32", "float16")

#: Default cap on the refit/assign rounds of one fit (:func:`prt.compress.cpca.fit`).
MAX_ITERATIONS = 100

#: The norms a fit minimises (``prt compress --metric``; :func:`compress`), the first the
#: default: ``radiance``, the mean squared error of the radiance shaded from the rows,
#: over view directions and for lighting whose SH coefficients are uncorrelated with
#: equal variance (for vector rows the plain norm; for glossy matrices each output
#: coefficient weighted by the BRDF's energy in its band,
#: :func:`prt.kinds.glossy.brdf_band_energy`); ``transfer``, the plain (Frobenius) norm
#: of the rows.
METRICS = ("radiance", "transfer")

#: Smallest band weight of the radiance metric, relative to the largest: a band the BRDF
#: does not reach still keeps a (tiny) weight, so that no direction is left unfitted.
MIN_BAND_WEIGHT = 1e-3


def radiance_scale(beta: np.ndarray, C: int, layout: str) -> NDArray[np.float64]:
    """The per-entry scale s (D,) of the radiance metric of matrix rows: output
    coefficient i (a matrix's first index, L_T = M L) weighted by sqrt(beta_l(i)), beta
    (order,) the BRDF's band energies (:func:`prt.kinds.glossy.brdf_band_energy`).
    ``layout``: ``rows`` (C*C floats (i, j), one channel), ``channels`` (3*C*C, (i, j, c))
    or ``triangle`` (the C (C + 1) / 2 upper-triangle entries of a symmetric matrix,
    :func:`prt.kinds.cpca.symmetric_rows`, each standing for (i, j) and (j, i): the mean
    of their squared weights)."""
    beta = np.asarray(beta, np.float64)
    w2 = np.maximum(beta, MIN_BAND_WEIGHT ** 2 * beta.max())
    w2 = w2[lm(order_of(C))[0]]  # each coefficient's band
    if layout == "triangle":
        i, j = np.triu_indices(C)
        return np.sqrt(0.5 * (w2[i] + w2[j]))
    return np.repeat(np.sqrt(w2), C * (3 if layout == "channels" else 1))


def _rows(X, base, clusters, components, seed, weights, progress, error=None,
          basis="float32", max_iterations=MAX_ITERATIONS, scale=None):
    """The CPCA of rows X; with ``scale`` (D,) > 0 fitted in the metric sum_d s_d^2 x_d^2
    (the rows X s fitted, the means and components divided by s: orthonormal in that
    metric, the weights unchanged)."""
    X = np.asarray(X, np.float64).reshape(X.shape[0], -1)
    fit = cpca.fit(X if scale is None else X * scale, clusters,
                   None if error is not None else components, seed=seed,
                   progress=progress, error=error, max_iterations=max_iterations)
    means, bases = (fit.means, fit.bases) if scale is None else \
        (fit.means / scale, fit.bases / scale)
    rows = CpcaRows(base, means.astype(basis), bases.astype(basis),
                    fit.cluster, fit.weights.astype(weights), 0.0, 0.0, fit.ranks)
    # the error of what is stored (rounded), against the source rows
    rows.error = float(((X - rows.reconstruct()) ** 2).sum())
    rows.energy = float((X * X).sum())
    return rows


def row_length(kind: str, C: int) -> int:
    """D, the floats of one vertex's row that :func:`compress` fits: C (``scalar``), 3C
    (``channel``), or for a glossy kind its matrices' C*C (or 3*C*C)."""
    tk = registry.get(kind)
    if isinstance(tk, GlossyKind):  # its matrices (the vector part is fitted alike)
        return C * C * tk.channels
    if isinstance(tk, VectorKind):
        return C * tk.channels
    raise PrtError(f"transfer kind {kind} has no CPCA rows (a compressed kind?)")


def check(kind: str, V: int, C: int, clusters: int, components: int | None,
          error: float | None = None, max_iterations: int = MAX_ITERATIONS) -> None:
    """ParamError unless K clusters and N components (or the variable-rate target
    ``error`` instead, :func:`prt.settings.relative_error`) can compress a transfer of
    ``kind`` with V vertices and C coefficients (K in [1, V], N in [0,
    :func:`row_length`]) in at most ``max_iterations`` (>= 1) rounds per fit; the check
    a precompute makes before it starts. PrtError for a compressed kind."""
    compressed_kind(kind)
    if isinstance(max_iterations, bool) or not isinstance(max_iterations, (int, np.integer)) \
            or max_iterations < 1:
        raise ParamError("max_iterations", f"must be an integer >= 1, got {max_iterations!r}")
    if (components is None) == (error is None):
        raise ParamError("components", "give either --components N or --error E (a "
                                       "relative RMS error), not both or neither")
    if error is not None:
        relative_error(error)
        components = 0
    D = row_length(kind, C)
    if isinstance(clusters, bool) or not isinstance(clusters, (int, np.integer)) \
            or clusters < 1:
        raise ParamError("clusters", f"must be an integer >= 1, got {clusters!r}")
    if clusters > V:
        raise ParamError("clusters", f"must be at most the {V} vertices, got {clusters}")
    if isinstance(components, bool) or not isinstance(components, (int, np.integer)) \
            or not 0 <= components <= D:
        raise ParamError("components", f"must be an integer in [0, {D}] (the {D} floats "
                                       f"of one vertex's {kind} transfer), got "
                                       f"{components!r}")


def compress(coeffs: Any, kind: str, clusters: int, components: int | None, seed: int = 0,
             weights: str = "float32", progress: Callable[[int, float], object] | None = None,
             error: float | None = None, basis: str = "float32",
             share_channels: bool = False,
             max_iterations: int = MAX_ITERATIONS, metric: str = METRICS[0],
             albedo: Any = None) -> CpcaRows | CpcaGlossy:
    """The compressed form of a transfer.

    Parameters
    ----------
    coeffs : the plain transfer of ``kind`` (an array, or a GlossyTransfer)
    kind : str, its kind (not a compressed one)
    clusters : int, K >= 1, at most the vertices (a glossy kind's matrices use at most
        one cluster per glossy vertex)
    components : int, N in [0, D], D the floats of one row: C = order**2 for ``scalar``,
        3C for ``channel``, C*C or 3*C*C for a glossy kind's matrices (its vector part
        keeps min(N, its row length) components)
        (None with ``error``)
    seed : int, the CPCA seed (same inputs and seed, same result)
    weights : "float32" or "float16", the storage type of the per-vertex weights
    progress : callable(iteration, error), optional
    error : float in (0, 1), optional, instead of ``components``: variable rate, each
        cluster the fewest components that keep its relative RMS reconstruction error
        at most ``error`` (:mod:`prt.compress.cpca`; the bound is on the float64 fit:
        float16 weights add their rounding, which the stored error reports)
    basis : "float32" or "float16", the storage type of the cluster means and
        components (float16 halves them; the stored error includes its rounding)
    share_channels : bool, for ``glossy_channel`` only: fit each glossy vertex's three
        channel matrices as three rows of C*C floats, so that every cluster's mean and
        components (C*C floats each, not 3*C*C) serve all channels
        (:attr:`prt.kinds.cpca.CpcaGlossy.rows_per_vertex`); K is then at most 3 G.
        Matrices that are exactly symmetric (``glossy`` shadowed or unshadowed: M_ij =
        integral of V y_i y_j) are always fitted as their C (C + 1) / 2 upper-triangle
        entries (:func:`prt.kinds.cpca.symmetric_rows`, Frobenius-isometric); per-channel
        interreflected matrices are not symmetric
    max_iterations : int >= 1, at most this many refit/assign rounds per fit (the
        glossy kinds fit their vector part and their matrices separately); the fit
        stops earlier when its error stops falling. A cap trades error for time: the
        error never rises from round to round, so any cap keeps a valid fit
    metric : str, the norm the fit minimises (:data:`METRICS`): ``radiance`` (default)
        weights a glossy matrix's output coefficients by the BRDF's band energy (its
        vertices' materials: ``specular``, ``exponent``, and ``albedo`` as the diffuse
        part), ``transfer`` fits the plain rows; vector rows are fitted plainly either
        way. Either way the stored error is the plain one of the stored rows
    albedo : (V, 3) array_like, optional, the vertices' diffuse albedo (the transfer
        file's), for the radiance metric of glossy matrices (default 0: the specular
        lobe alone)

    Returns
    -------
    CpcaRows or CpcaGlossy, of kind ``cpca_<kind>``

    Raises
    ------
    ParamError for an impossible K, N or weight type; PrtError for a compressed or
    non-finite transfer.
    """
    target = compressed_kind(kind)  # refuses a compressed one
    source = registry.get(kind)
    V, C = source.check(coeffs)
    for name, value in (("weights", weights), ("basis", basis)):
        if value not in WEIGHT_TYPES:
            raise ParamError(name, f"must be one of {', '.join(WEIGHT_TYPES)}, got "
                                   f"{value!r}")
    if share_channels and getattr(source, "channels", 1) != 3:
        raise ParamError("share_channels", f"needs a per-channel glossy kind "
                                           f"(glossy_channel), not {kind}")
    check(kind, V, C, clusters, components, error, max_iterations)
    if metric not in METRICS:
        raise ParamError("metric", f"must be one of {', '.join(METRICS)}, got {metric!r}")
    rounds = {"max_iterations": int(max_iterations)}
    if not hasattr(coeffs, "matrix"):  # vector transfer
        out = _rows(coeffs, kind, clusters, components, seed, weights, progress, error,
                    basis, **rounds)
    else:
        source = source.unpack(coeffs, V, C)
        M = np.asarray(source.matrix)
        layout = "rows" if M.ndim == 3 else "channels"
        if share_channels and M.shape[0]:  # (G, C, C, 3) -> rows (g, c): (3 G, C, C)
            M, layout = M.transpose(0, 3, 1, 2).reshape(-1, C, C), "rows"
        elif M.ndim == 3 and C > 1 and M.shape[0] and np.array_equal(M, M.transpose(0, 2, 1)):
            # exactly symmetric (shadowed, unshadowed): fit the upper triangles
            M, layout = symmetric_rows(M), "triangle"
        G = M.shape[0]
        if G:
            scale = None
            if metric == "radiance":
                diffuse = np.zeros((source.specular.shape[0], 3))
                if albedo is not None:  # matrix row rows[v] belongs to vertex v
                    at = np.flatnonzero(source.rows >= 0)
                    diffuse[source.rows[at]] = np.asarray(albedo, np.float64)[at]
                scale = radiance_scale(brdf_band_energy(diffuse, source.specular,
                                                        source.exponent, order_of(C)),
                                       C, layout)
            mat = _rows(M, kind, min(clusters, G), components, seed, weights,
                        progress, error, basis, **rounds, scale=scale)
        else:  # no glossy vertex: nothing to fit
            mat = _empty_rows(kind, C * C * (1 if M.ndim == 3 else 3), components or 0, weights, basis)
        vec = _rows(source.vector, source_vector_name(kind), clusters,
                    None if error is not None else min(cast(int, components),
                                                       source.vector[0].size),
                    seed, weights, progress, error, basis, **rounds)
        out = CpcaGlossy(kind, vec, mat, source.rows, source.normals, source.specular,
                         source.exponent)
    target.check(out)
    return out


def source_vector_name(kind: str) -> str:
    """The vector kind of a glossy kind's vector part."""
    tk = registry.get(kind)
    if not isinstance(tk, GlossyKind):
        raise PrtError(f"transfer kind {kind} has no vector part (not a glossy kind)")
    return tk.vector_kind.name


def _empty_rows(kind, D, N, weights, basis="float32"):
    return CpcaRows(kind, np.zeros((1, D), basis), np.zeros((1, N, D), basis),
                    np.zeros(0, np.int32), np.zeros((0, N), weights), 0.0, 0.0)


def compress_data(data: TransferData, clusters: int, components: int | None, seed: int = 0,
                  weights: str = "float32",
                  progress: Callable[[int, float], object] | None = None,
                  error: float | None = None, basis: str = "float32",
                  share_channels: bool = False,
                  max_iterations: int = MAX_ITERATIONS,
                  metric: str = METRICS[0]) -> TransferData:
    """A :class:`prt.io.transferfile.TransferData` with its transfer compressed
    (:func:`compress`, the radiance metric with the file's albedo); everything else is
    shared."""
    if is_compressed(data.kind):
        raise PrtError(f"transfer is already compressed (kind {data.kind}, "
                       f"{_counts(data.coeffs)}): compress the uncompressed file instead")
    out = compress(data.coeffs, data.kind, clusters, components, seed, weights, progress,
                   error, basis, share_channels, max_iterations, metric, data.albedo)
    return dataclasses.replace(data, coeffs=out, kind=out.kind)


def _counts(c):
    rows = getattr(c, "matrix", c)
    if not rows.variable:
        return f"K = {rows.clusters}, N = {rows.components}"
    mean = rows.stored_weights / max(rows.cluster.size, 1)
    return (f"K = {rows.clusters}, N = {rows.ranks.min()}..{rows.ranks.max()} per "
            f"cluster ({mean:.3g} per vertex)")


def summary(source_bytes: int, compressed: CpcaRows | CpcaGlossy) -> str:
    """One line: bytes before and after, the ratio and the relative RMS reconstruction
    error of each compressed part."""
    parts = ([("vector", compressed.vector), ("matrix", compressed.matrix)]
             if isinstance(compressed, CpcaGlossy) else [("transfer", compressed)])
    errors = ", ".join(f"{name} {100 * r.relative_error:.3g}%" for name, r in parts)
    ratio = source_bytes / compressed.nbytes if compressed.nbytes else float("inf")
    return (f"{_counts(compressed)}: {source_bytes / 2**20:.3g} MiB -> "
            f"{compressed.nbytes / 2**20:.3g} MiB ({ratio:.3g}x smaller), relative RMS "
            f"reconstruction error {errors}")
