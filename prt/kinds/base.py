"""The interface every transfer kind implements (:mod:`prt.kinds.registry`).

Letters: V vertices, C = order**2 coefficients in ``prt.sh.layout`` order. A kind's
*plain* form is what a precompute returns and a transfer file stores; its *packed* form
is the layout its shading kernel streams every frame (made once by :meth:`pack`).
For the diffuse kinds outgoing radiance is L_o,c(v) = (rho_c(v) / pi) (T(v) . L)_c for
lighting coefficients L (C, 3); a *view-dependent* kind (a glossy transfer matrix) also
reads each vertex's unit direction toward the viewer, in the world frame.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import NDArray


class TransferKind:
    """One representation of transfer.

    Attributes
    ----------
    name : str, the registry key, stored in transfer files
    shape_rule : str, the plain shape in words, e.g. ``"(V, C)"``
    members : tuple of str, the transfer-file members holding the plain form
    view_dependent : bool, whether :meth:`shade` needs the view directions
    per_pixel : bool, whether images shade it per pixel (:mod:`prt.render.glossy`) from
        :meth:`transferred` and :meth:`shade_diffuse` (the glossy kinds) instead of
        interpolating per-vertex radiance
    """

    name = ""
    shape_rule = ""
    members: tuple[str, ...] = ()
    view_dependent = False
    per_pixel = False

    def matches(self, shape: tuple[int, ...]) -> bool:
        """True when a plain array of ``shape`` is of this kind."""
        raise NotImplementedError

    def plain_shape(self, n_vertices: int, n_coeffs: int) -> tuple[int, ...]:
        """The plain shape for V vertices and C coefficients."""
        raise NotImplementedError

    def bytes_per_vertex(self, n_coeffs: int, itemsize: int = 4) -> int:
        """Bytes of one vertex's plain transfer at C = ``n_coeffs`` (``itemsize`` 4 for
        float32, 2 for float16), for the memory estimates (:mod:`prt.memory`). The
        default is the plain shape's size; a kind whose working form is larger (a
        compressed kind's decoded rows, a glossy kind's matrices) overrides it."""
        n = 1
        for d in self.plain_shape(1, n_coeffs):
            n *= d
        return n * itemsize

    def sample_bytes(self, n_coeffs: int) -> int:
        """Bytes a frame of this kind keeps per camera sample beyond the visibility buffer
        (the memory estimates, :mod:`prt.render.tiles`): 0, except for per-pixel kinds."""
        return 0

    def check(self, coeffs: Any) -> tuple[int, int]:
        """Validate a plain array (shape, dtype); returns (V, C). Raises PrtError."""
        raise NotImplementedError

    def pack(self, coeffs: Any) -> Any:
        """The packed array of a plain one (any memory layout; read-only result)."""
        raise NotImplementedError

    def unpack(self, data: Any, n_vertices: int, n_coeffs: int) -> Any:
        """The plain array (a new C-contiguous copy) of a packed one."""
        raise NotImplementedError

    def shade(self, data: Any, n_vertices: int, light: np.ndarray, albedo: np.ndarray, out: np.ndarray,
              packed: bool, view: np.ndarray | None = None) -> int:
        """out (V, 3) float32, the outgoing radiance of every vertex (albedo/pi * T . light
        for the diffuse kinds), from the plain (``packed`` False, C-contiguous) or packed
        form; ``view`` (V, 3) float64 unit directions toward the viewer, given (and
        validated) exactly when the kind is view-dependent. Returns the number of
        non-finite results."""
        raise NotImplementedError

    def slot_order(self, data: Any) -> tuple[NDArray[np.int32], int] | None:
        """The order in which :meth:`shade_slots` writes the packed ``data``'s radiance,
        when its kernel streams faster in an order of its own than in vertex order:
        (slot (V,) int32, each vertex's row; S, the rows, some of them padding). None
        (the default): vertex order is the kernel's own."""
        return None

    def shade_slots(self, data: Any, light: np.ndarray, albedo: np.ndarray,
                    out: np.ndarray) -> int:
        """:meth:`shade` of packed ``data`` in the kind's :meth:`slot_order`: albedo and
        out are (S, 3) float32, row ``slot[v]`` holding vertex v (padding rows: albedo
        0). Only for kinds whose slot order is not None."""
        raise NotImplementedError

    def diffuse_part(self, coeffs: Any) -> tuple[str, Any]:
        """(kind name, transfer) of the view-independent diffuse transfer of every vertex
        in a plain form the diffuse kinds shade (L_o = rho / pi T . L): the transfer
        itself for a view-independent kind. A view-dependent kind returns its vector
        part (its glossy vertices' view-dependent lobes left out), e.g. for a baked
        vertex colour (``prt export``)."""
        return self.name, coeffs

    def decompress(self, coeffs: Any) -> Any:
        """The source kind's plain transfer (a compressed kind decodes its rows); the
        transfer itself for an uncompressed kind."""
        return coeffs

    def transferred(self, data: Any, light: np.ndarray, out: np.ndarray | None = None) -> NDArray[np.float32]:
        """Per-pixel kinds: the transferred incident radiance (G, C, 3) float32 of their
        view-dependent vertices for lighting (C, 3)."""
        raise NotImplementedError

    def shade_diffuse(self, data: Any, n_vertices: int, light: np.ndarray, albedo: np.ndarray,
                      out: np.ndarray) -> int:
        """Per-pixel kinds: out (V, 3) the radiance of the view-independent vertices (0 at
        the others). Returns the number of non-finite results."""
        raise NotImplementedError

    def features(self, coeffs: Any) -> NDArray[np.float64]:
        """(V, K) float64 per-vertex feature vectors for adaptive refinement
        (:mod:`prt.transfer.refine`): the Euclidean distance between two vertices'
        features is how much their transfer differs, independently of any lighting, as a
        fraction of the brightest vertex's response.

        The default flattens each vertex's plain form and divides it by the largest
        absolute first entry (the DC term) over the mesh. For vector transfer that is the
        largest change of outgoing radiance, over every lighting whose SH coefficient
        vector has the norm of a uniform sky, relative to the brightest vertex's radiance
        under that sky (|dT . L| <= |dT| |L|, with equality for L along dT). A kind whose
        plain form does not start with its DC term, or whose entries are not linear in
        the radiance (a matrix kind weighting directions, a compressed kind), overrides
        this: e.g. a glossy matrix kind returns its flattened (C x C) matrix divided by
        its largest DC-to-DC entry, the Frobenius norm then bounding the change of exit
        radiance for any unit lighting and view.
        """
        X = np.asarray(coeffs, np.float64).reshape(np.shape(coeffs)[0], -1)
        dc = np.max(np.abs(X[:, 0]), initial=0.0)
        return X / (dc if dc > 0 else 1.0)

    def concat(self, first: Any, then: Any) -> Any:
        """The plain transfer of vertices 0..V1-1 (``first``) followed by V1..V1+V2-1
        (``then``), in ``first``'s storage type (adaptive refinement grows meshes so)."""
        return np.concatenate([first, np.asarray(then).astype(first.dtype)])

    def to_members(self, coeffs: Any) -> dict[str, Any]:
        """The transfer-file members (name -> array) of a plain array."""
        raise NotImplementedError

    def from_members(self, read: Callable[[str], Any]) -> Any:
        """The plain array from a file; ``read(name)`` returns one member."""
        raise NotImplementedError
