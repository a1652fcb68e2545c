"""Per-vertex shading: the dot product of SH transfer with SH lighting, every frame.

For every vertex v and colour channel c (docs/ARCHITECTURE.md, "Transfer"):

    L_o,c(v) = (rho_c(v) / pi) * (T(v) . L)_c

where T is the transfer of incident irradiance (no albedo) in the form of its kind
(:mod:`prt.kinds`), L the (C, 3) radiance coefficients of the lighting (index
i = l*(l+1) + m, :mod:`prt.sh.layout`) and rho the linear-RGB vertex albedo. The result is
outgoing radiance in the units of the environment map.

:func:`shade` checks shapes, dtypes, contiguity and finiteness and allocates the output;
the arithmetic is the kind's kernel. :func:`prepare` packs a transfer once into the
layout its kernel streams fastest (:class:`PackedTransfer`), with bit-for-bit the same
results: the form a renderer uses every frame.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from prt.errors import PrtError
from prt.kinds import registry
from prt.kinds.base import TransferKind

__all__ = ["PackedTransfer", "prepare", "shade", "transfer_bytes"]


class PackedTransfer:
    """Transfer in the packed layout of its kind (made by :func:`prepare`).

    Attributes
    ----------
    data : ndarray, read-only, the kind's packed layout (e.g. (V/B, C, B) tiles for
        ``scalar``, :mod:`prt.kinds.vector`)
    kind : prt.kinds.base.TransferKind
    n_vertices : int, V
    n_coeffs : int, C = order**2
    dtype : numpy.dtype, float32 or float16, the storage type of the source transfer
    shape : tuple, the plain shape of the kind
    nbytes : int, bytes one :func:`shade` call streams (``data.nbytes``, padding included)
    slot_of : (V,) int32 or None, each vertex's row in the kind's own radiance order
        (:meth:`prt.kinds.base.TransferKind.slot_order`), None for vertex order
    n_slots : int, S, the rows of that order (V for vertex order)
    """

    __slots__ = ("data", "kind", "n_vertices", "n_coeffs", "slot_of", "n_slots")

    def __init__(self, data: Any, kind: TransferKind, n_vertices: int, n_coeffs: int) -> None:
        self.data = data
        self.kind = kind
        self.n_vertices = int(n_vertices)
        self.n_coeffs = int(n_coeffs)
        order = kind.slot_order(data)
        self.slot_of: NDArray[np.int32] | None = None
        self.n_slots = self.n_vertices
        if order is not None:
            self.slot_of, self.n_slots = order

    @property
    def dtype(self) -> np.dtype:
        return self.data.dtype

    @property
    def shape(self) -> tuple[int, ...]:
        return self.kind.plain_shape(self.n_vertices, self.n_coeffs)

    @property
    def nbytes(self) -> int:
        return int(self.data.nbytes)

    def unpack(self) -> Any:
        """The plain array (a new C-contiguous copy)."""
        return self.kind.unpack(self.data, self.n_vertices, self.n_coeffs)

    def __repr__(self) -> str:
        return (f"PackedTransfer(kind={self.kind.name}, shape={self.shape}, "
                f"dtype={self.dtype.name}, nbytes={self.nbytes})")


def _check_view(kind, view, V):
    """The view directions as a C-contiguous (V, 3) float64 array, or None."""
    if not kind.view_dependent:
        if view is not None:
            raise PrtError(f"transfer kind {kind.name!r} is view-independent: give no view")
        return None
    if view is None:
        raise PrtError(f"transfer kind {kind.name!r} is view-dependent: give the view "
                       f"directions (V, 3)")
    v = np.ascontiguousarray(view, dtype=np.float64)
    if v.shape != (V, 3) or not np.all(np.isfinite(v)):
        raise PrtError(f"view must be finite with shape ({V}, 3), got {v.shape}")
    if V and np.max(np.abs(np.linalg.norm(v, axis=1) - 1.0)) > 1e-6:
        raise PrtError("view directions must be unit vectors")
    return v


def _kind_of(transfer, kind):
    if not isinstance(transfer, np.ndarray) and not isinstance(
            getattr(transfer, "kind", None), str):
        raise PrtError(f"transfer must be a numpy array, a structured transfer of a kind "
                       f"or a PackedTransfer, got {type(transfer).__name__}")
    return registry.infer(transfer) if kind is None else registry.get(kind)


def prepare(transfer: Any, kind: str | None = None) -> PackedTransfer:
    """Pack a transfer once (at load time) into the layout every frame streams fastest.

    Parameters
    ----------
    transfer : ndarray in the plain form of its kind, float32 or float16, or
        PackedTransfer (returned unchanged). Any memory layout is accepted here (this
        is the one copy).
    kind : str, optional, the transfer kind (inferred from the shape when None)

    Returns
    -------
    PackedTransfer
        Same values and dtype; :func:`shade` gives bit-for-bit the same result for it as
        for ``transfer``.
    """
    if isinstance(transfer, PackedTransfer):
        return transfer
    tk = _kind_of(transfer, kind)
    V, C = tk.check(transfer)
    return PackedTransfer(tk.pack(transfer), tk, V, C)


def transfer_bytes(transfer: Any) -> int:
    """Bytes one :func:`shade` call streams from ``transfer`` (its ``nbytes``)."""
    if isinstance(transfer, PackedTransfer):
        return transfer.nbytes
    return int(np.asarray(transfer).nbytes)


def shade(transfer: Any, light: ArrayLike, albedo: ArrayLike, out: np.ndarray | None = None,
          kind: str | None = None, view: ArrayLike | None = None,
          slots: bool = False) -> NDArray[np.float32]:
    """Outgoing radiance at every vertex: ``(albedo/pi) * transfer . light``.

    Parameters
    ----------
    transfer : ndarray (C-contiguous, float32 or float16) or PackedTransfer
        Transfer of incident irradiance per vertex (no albedo), C = order**2 coefficients
        in ``prt.sh.layout`` order (i = l*(l+1) + m), in the plain form of its kind:
        (V, C) for ``scalar`` (shared by the R, G, B channels), (V, C, 3) for
        ``channel`` (one transfer vector per channel). A :class:`PackedTransfer` from
        :func:`prepare` gives the same result, faster (the form to use every frame).
    light : (C, 3) array_like, float
        Radiance coefficients of the lighting, L_i = integral of L(w) y_i(w) dw, same
        order as ``transfer`` (truncate or zero-pad a lighting of another order first).
    albedo : (V, 3) or (3,) array_like, float
        Linear-RGB diffuse albedo rho per vertex (or one for all), usually in [0, 1].
    out : (V, 3) float32 ndarray, C-contiguous, optional
        Where to write the result (reused across frames to avoid allocation).
    kind : str, optional
        The transfer kind of a plain array (:mod:`prt.kinds`); inferred from its shape
        when None. A PackedTransfer carries its own.
    view : (V, 3) array_like, float, optional
        Unit directions from each vertex toward the viewer (world frame), for a
        view-dependent kind (and only for one: the diffuse kinds take none).
    slots : bool, optional
        Work in the kind's own order (a :class:`PackedTransfer` only): ``albedo`` and
        ``out`` are (S, 3), row ``transfer.slot_of[v]`` for vertex v, S =
        ``transfer.n_slots`` (padding rows are never read; give them albedo 0). The
        order the kernel streams fastest, which a renderer reads with its faces
        renumbered once (:class:`prt.render.renderer.Renderer`); vertex order (S = V)
        for kinds without one.

    Returns
    -------
    (V, 3) float32 ndarray (or (S, 3) with ``slots``)
        Outgoing radiance L_o per vertex and channel, in the environment map's units.

    Raises
    ------
    PrtError
        On wrong shapes, dtypes, non-contiguous transfer, or non-finite input.

    Notes
    -----
    Finiteness of ``transfer`` and ``albedo`` is checked on the output, inside the
    kernels as each result is stored: any NaN or Inf in a vertex's transfer or albedo
    makes that vertex's result non-finite (Inf * 0 is NaN), so counting non-finite
    results proves the (V, C) input clean without a second pass over it (which would
    double the cost of this memory-bound call).
    """
    packed = isinstance(transfer, PackedTransfer)
    if slots and not packed:
        raise PrtError("slots=True shades a PackedTransfer (prepare it once)")
    if packed:
        tk, data = transfer.kind, transfer.data
        V, C = transfer.n_vertices, transfer.n_coeffs
    else:
        tk, data = _kind_of(transfer, kind), transfer
        V, C = tk.check(transfer)
        if isinstance(transfer, np.ndarray) and not transfer.flags.c_contiguous:
            raise PrtError("transfer must be C-contiguous (it is streamed in storage order);"
                           " use np.ascontiguousarray or prt.shading.shade.prepare once, "
                           "not per frame")
    light = np.asarray(light, dtype=np.float64)
    if light.shape != (C, 3):
        raise PrtError(f"light must have shape ({C}, 3) to match the transfer's {C} "
                       f"coefficients, got {light.shape}")
    if not np.all(np.isfinite(light)):
        raise PrtError("light coefficients contain NaN or Inf")
    light = np.ascontiguousarray(light)
    own = slots and transfer.slot_of is not None
    S = transfer.n_slots if own else V
    albedo = np.asarray(albedo, dtype=np.float32)
    if albedo.shape == (3,):
        albedo = np.broadcast_to(albedo, (S, 3))
    if albedo.shape != (S, 3):
        raise PrtError(f"albedo must have shape ({S}, 3) or (3,), got {albedo.shape}")
    albedo = np.ascontiguousarray(albedo)
    if out is None:
        out = np.empty((S, 3), dtype=np.float32)
    elif (not isinstance(out, np.ndarray) or out.shape != (S, 3) or out.dtype != np.float32
          or not out.flags.c_contiguous or not out.flags.writeable):
        raise PrtError(f"out must be a writeable C-contiguous ({S}, 3) float32 array")

    view = _check_view(tk, view, V)
    if own:
        bad = tk.shade_slots(data, light, albedo, out)
    else:
        bad = tk.shade(data, V, light, albedo, out, packed, view)
    if bad:
        raise PrtError(f"shading produced NaN/Inf at {bad} of {V} vertices: the transfer or "
                       "albedo contains NaN or Inf there (corrupt transfer file?), or the "
                       "radiance exceeds float32")
    return out
