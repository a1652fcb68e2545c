"""Policy in one place: the transfer settings, their validation, and the limits of every
parameter a user can set.

This module imports no numba (it is read by the scene parser, the precompute engine, the
transfer file and the CLI alike, and must stay cheap to import). Library errors name the
*parameter* (:class:`prt.errors.ParamError`: ``samples must be ...``); the CLI maps the
parameter to its flag (``--samples must be ...``) and the scene parser to the line of its
key.

Interreflection has one default everywhere: bounce until converged
(:data:`DEFAULT_TOLERANCE`); a fixed ``bounces`` count is asked for explicitly and then
replaces the tolerance.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

from prt.errors import ParamError

#: Transfer modes (estimators) and the transfer kind (:mod:`prt.kinds`) each produces.
MODE_KIND = {"unshadowed": "scalar", "shadowed": "scalar", "interreflected": "channel"}
MODES = tuple(MODE_KIND)

#: Largest Phong exponent of a glossy material: such a lobe is ~1 degree wide, far
#: sharper than any order <= MAX_ORDER resolves (the precompute warns which order would
#: hold a lobe), and the SH lobe tables grow like its square root.
MAX_EXPONENT = 1e4

#: Environment map layouts (docs/CONVENTIONS.md).
LAYOUTS = ("latlong", "angular", "cube")

#: Interreflection stops when a bounce adds at most this fraction of the largest
#: accumulated coefficient (per channel), unless a fixed ``bounces`` count is given. A
#: fixed 2 bounces leaves 4-7% of the light of the shipped scenes out on average (over
#: 40% in their crevices, where most light is bounced); at 1e-4 the neglected tail of the
#: geometric series is below 1e-3 of the total for albedos up to 0.9, and the extra
#: bounces are sparse products costing a fraction of the ray casting.
DEFAULT_TOLERANCE = 1e-4

#: Upper limit on bounces, fixed or when iterating to a tolerance: a closed room of
#: albedo 0.99 needs ~1400 bounces to converge to 1e-6; 10000 only guards against
#: rho >= 1 loops (1e9 bounces would run for days).
MAX_BOUNCES = 10000

#: Highest order accepted by the public functions. The recurrence itself is stable far
#: beyond this; the limit exists to catch absurd requests (C = order**2 per direction).
MAX_ORDER = 64

#: Seeds are 63-bit non-negative integers (they feed a 64-bit hash).
MAX_SEED = 2**63 - 1

#: Visibility samples per pixel of a rendered image.
MAX_SPP = 256

#: Largest image side in pixels.
MAX_IMAGE_SIDE = 16384

#: Most worker processes ``--cluster local:N`` starts on one machine.
MAX_LOCAL_WORKERS = 1024

#: Address schemes of a Dask scheduler ``--cluster`` accepts (``tls`` needs the
#: scheduler's certificates in the Dask configuration).
CLUSTER_SCHEMES = ("tcp", "tls")

#: Frames of a relighting animation, and its frame rate (frames per second).
MAX_FRAMES = 100000
MAX_FPS = 100.0


# ---------------------------------------------------------------- validators


def _integer(value, param, what):
    if isinstance(value, bool):
        raise ParamError(param, f"must be {what}, got {value!r}")
    try:
        v = int(value)
    except (TypeError, ValueError, OverflowError):
        raise ParamError(param, f"must be {what}, got {value!r}") from None
    if v != value:
        raise ParamError(param, f"must be {what}, got {value!r}")
    return v


def positive_int(value: Any, param: str, limit: int | None = None) -> int:
    """``value`` as an int >= 1 (and <= ``limit``); ParamError naming ``param``."""
    return _int_in(value, param, 1, limit)


def nonneg_int(value: Any, param: str, limit: int | None = None) -> int:
    """``value`` as an int >= 0 (and <= ``limit``); ParamError naming ``param``."""
    return _int_in(value, param, 0, limit)


def _int_in(value, param, low, limit):
    if limit is not None:
        what = f"an integer in {low}..{limit}"
    else:
        what = "a positive integer" if low == 1 else "a non-negative integer"
    v = _integer(value, param, what)
    if v < low or (limit is not None and v > limit):
        raise ParamError(param, f"must be {what}, got {value!r}")
    return v


def relative_error(value: Any, param: str = "error") -> float:
    """``value`` as a float in (0, 1), a relative RMS error target (1 is met without any
    effort, 0 only losslessly); ParamError naming ``param``."""
    try:
        v = float(value) if not isinstance(value, (bool, str)) else math.nan
    except (TypeError, ValueError, OverflowError):
        v = math.nan
    if not 0.0 < v < 1.0:  # NaN fails too
        raise ParamError(param, "must be a relative RMS error in (0, 1), e.g. 0.01 for "
                                f"1%, got {value!r}")
    return v


def positive_float(value: Any, param: str, limit: float | None = None) -> float:
    """``value`` as a finite float > 0 (and <= ``limit``); ParamError naming ``param``."""
    what = "a positive number" if limit is None else f"a number in (0, {limit:g}]"
    try:
        v = float(value) if not isinstance(value, bool) else math.nan
    except (TypeError, ValueError, OverflowError):
        v = math.nan
    if not (v > 0.0 and math.isfinite(v)) or (limit is not None and v > limit):
        raise ParamError(param, f"must be {what}, got {value!r}")
    return v


def check_exponent(exponent: Any, param: str = "exponent") -> float:
    """A Phong exponent: a finite float in [0, MAX_EXPONENT] (non-integers allowed)."""
    try:
        e = float(exponent) if not isinstance(exponent, bool) else math.nan
    except (TypeError, ValueError, OverflowError):
        e = math.nan
    if not (0.0 <= e <= MAX_EXPONENT):
        raise ParamError(param, f"must be a finite number in [0, {MAX_EXPONENT:g}], "
                                f"got {exponent!r}")
    return e


def check_order(order: Any, param: str = "order") -> int:
    """Validate an SH order n (bands 0 .. n-1, n*n coefficients), 1 .. MAX_ORDER, as int.

    Raises :class:`prt.errors.ParamError` naming the parameter ``param``.
    """
    try:
        o = int(order)
    except (TypeError, ValueError):
        raise ParamError(param, f"must be an integer, got {order!r}") from None
    if o != order or not (1 <= o <= MAX_ORDER):
        raise ParamError(param, f"must be an integer in 1..{MAX_ORDER}, got {order!r}")
    return o


def check_seed(seed: Any, param: str = "seed") -> int:
    """A seed: an integer in [0, 2**63)."""
    return nonneg_int(seed, param, MAX_SEED)


def check_mode(mode: Any, param: str = "mode") -> str:
    if mode not in MODE_KIND:
        raise ParamError(param, f"must be one of {', '.join(MODES)}, got {mode!r}")
    return mode


def check_layout(layout: Any, param: str = "layout") -> str:
    if layout not in LAYOUTS:
        raise ParamError(param, f"must be one of {', '.join(LAYOUTS)}, got {layout!r}")
    return layout


# ---------------------------------------------------------------- refinement

#: Default refinement tolerance: the largest change of transfer allowed across an edge,
#: as a fraction of the brightest vertex's response (:meth:`prt.kinds.base.TransferKind.
#: features`). The Monte Carlo noise of that measure (two seeds, shadowed, the shipped
#: Cornell box and bunny) is 0.024-0.029 on the median edge and 0.064-0.071 at the 99th
#: percentile with 256 rays per vertex, 0.008-0.010 and 0.022-0.025 with 1024: at the
#: scenes' 1024 rays, 0.05 is twice the noise of nearly every edge, while the contact
#: shadows and creases that refinement is for change by 0.2-1.
DEFAULT_REFINE_TOLERANCE = 0.05

#: Most vertices a refined mesh may have: face indices are stored as int32.
MAX_VERTICES = 2**31 - 1


@dataclass(frozen=True)
class Refinement:
    """Adaptive refinement (``[transfer] refine = { max_vertices = N, tolerance = t }``,
    ``prt precompute --refine N[,t]``): split the edges across which the transfer changes
    by more than ``tolerance`` until none does or the mesh has ``max_vertices``.

    Raises ParamError naming ``refine``.
    """

    max_vertices: int
    tolerance: float = DEFAULT_REFINE_TOLERANCE

    def __post_init__(self) -> None:
        for name, check in (("max_vertices", lambda v, p: positive_int(v, p, MAX_VERTICES)),
                            ("tolerance", positive_float)):
            try:
                object.__setattr__(self, name, check(getattr(self, name), name))
            except ParamError as exc:  # the parameter is refine, the detail names the field
                raise ParamError("refine", str(exc)) from None

    @classmethod
    def of(cls, value: Refinement | str | dict[str, Any], param: str = "refine") -> Refinement:
        """From a table ``{max_vertices = N, tolerance = t}``, the text ``"N[,t]"``, or a
        Refinement (returned as is); ParamError naming ``param`` otherwise."""
        if isinstance(value, cls):
            return value
        if isinstance(value, str):
            parts = [p.strip() for p in value.split(",")]
            if len(parts) > 2 or not parts[0]:
                raise ParamError(param, f"must be N or N,TOLERANCE, got {value!r}")
            try:
                n = int(parts[0])
                t = float(parts[1]) if len(parts) == 2 else DEFAULT_REFINE_TOLERANCE
            except ValueError:
                raise ParamError(param, f"must be N or N,TOLERANCE, got {value!r}") from None
            return cls(n, t)
        if isinstance(value, dict):
            extra = set(value) - {"max_vertices", "tolerance"}
            if extra or "max_vertices" not in value:
                raise ParamError(param, "must be a table { max_vertices = N, tolerance = t }"
                                 f" (tolerance optional), got keys {sorted(value)}")
            return cls(value["max_vertices"],
                       value.get("tolerance", DEFAULT_REFINE_TOLERANCE))
        raise ParamError(param, f"must be a table {{ max_vertices = N, tolerance = t }}, "
                         f"got {value!r}")


@dataclass(frozen=True)
class Compression:
    """CPCA compression of a finished transfer (``[transfer] compress = { clusters = K,
    components = N }`` or ``{ clusters = K, error = E }``, ``prt compress --clusters K
    --components N`` or ``--error E``; :mod:`prt.compress`): K clusters of N principal
    components each, or of the fewest components per cluster that keep its relative RMS
    reconstruction error at most E (variable rate; exactly one of the two is set).
    Whether N fits the transfer (at most its floats per vertex) and K its vertices is
    checked against the transfer. Raises ParamError naming ``compress``."""

    clusters: int
    components: int | None = None
    error: float | None = None

    def __post_init__(self) -> None:
        checks: list = [("clusters", positive_int)]
        if (self.components is None) == (self.error is None):
            raise ParamError("compress", "needs exactly one of components = N and error = E")
        checks.append(("components", nonneg_int) if self.error is None else
                      ("error", relative_error))
        for name, check in checks:
            try:
                object.__setattr__(self, name, check(getattr(self, name), name))
            except ParamError as exc:  # the parameter is compress, the detail the field
                raise ParamError("compress", str(exc)) from None

    @classmethod
    def of(cls, value: Compression | dict[str, Any], param: str = "compress") -> Compression:
        """From a table ``{ clusters = K, components = N }`` or ``{ clusters = K, error
        = E }``, or a Compression."""
        if isinstance(value, cls):
            return value
        if not isinstance(value, dict) or set(value) not in ({"clusters", "components"},
                                                             {"clusters", "error"}):
            raise ParamError(param, "must be a table { clusters = K, components = N } or "
                             f"{{ clusters = K, error = E }}, got {value!r}")
        return cls(value["clusters"], value.get("components"), value.get("error"))


def check_cluster(spec: Any, param: str = "cluster") -> str:
    """Where a precompute runs: ``local:N`` (N worker processes on this machine) or the
    address ``tcp://HOST:PORT`` (or ``tls://``) of a running Dask scheduler. Returned
    unchanged when valid. It is an execution option, never part of
    :class:`TransferSettings`: the result does not depend on it."""
    if not isinstance(spec, str):
        raise ParamError(param, f"must be 'local:N' or 'tcp://HOST:PORT', got {spec!r}")
    if spec.startswith("local:"):
        n = spec[6:]
        if not (n.isdigit() and 1 <= int(n) <= MAX_LOCAL_WORKERS):
            raise ParamError(param, f"must be 'local:N' with N in 1..{MAX_LOCAL_WORKERS} "
                             f"worker processes, got {spec!r}")
        return spec
    scheme, sep, rest = spec.partition("://")
    host, colon, port = rest.rpartition(":")
    if (sep and scheme in CLUSTER_SCHEMES and colon and host.strip("[]")
            and port.isdigit() and 1 <= int(port) <= 65535 and "/" not in rest):
        return spec
    raise ParamError(param, f"must be 'local:N' (N in 1..{MAX_LOCAL_WORKERS}) or a scheduler "
                     f"address 'tcp://HOST:PORT', got {spec!r}")


# ---------------------------------------------------------------- transfer settings

#: What a vertex's transfer is (:class:`TransferSettings` ``vertex_transfer``).
VERTEX_TRANSFERS = ("face_limit", "point")

#: The default vertex definition: the vertex point, which keeps the closed forms exact (a
#: convex object sees the whole sky) and prt 0.1's results (README, "Vertex transfer").
DEFAULT_VERTEX_TRANSFER = "point"


def check_vertex_transfer(value: Any, param: str = "vertex_transfer") -> str:
    """One of :data:`VERTEX_TRANSFERS`."""
    if value not in VERTEX_TRANSFERS:
        raise ParamError(param, f"must be one of {', '.join(VERTEX_TRANSFERS)}, got {value!r}")
    return value



@dataclass(frozen=True)
class TransferSettings:
    """What a precompute computes: one validated object (the ``[transfer]`` table of a
    scene, the precompute flags, the arguments of :func:`prt.transfer.compute.compute`).

    Attributes
    ----------
    order : int, SH order n (C = n**2 coefficients), 1..64
    mode : str, one of :data:`MODES`
    samples : int >= 1, rays per vertex (unused by ``unshadowed``, which is exact)
    bounces : int or None, a fixed number of interreflection bounces (0..MAX_BOUNCES)
    tolerance : float or None, bounce until a bounce adds at most this fraction of the
        largest accumulated coefficient (per channel). Exactly one of ``bounces`` and
        ``tolerance`` is set after validation: neither given means
        ``tolerance = DEFAULT_TOLERANCE`` (converged), both given is an error.
    seed : int in [0, 2**63)
    refine : Refinement or None, adaptive refinement of the mesh (None: the mesh as
        built); run by :func:`prt.transfer.refine.refine`, never by the per-vertex
        engine :func:`prt.transfer.compute.compute`, which ignores it
    vertex_transfer : str, one of :data:`VERTEX_TRANSFERS`: what a vertex's transfer
        is. ``"face_limit"``: the average of the limits of the surface just inside each
        adjacent face, weighted by corner angle (:mod:`prt.geometry.fans`), which is
        what a per-pixel renderer shading the faces sees at the vertex; ``"point"``: the
        transfer of the vertex point itself with its own normal (rays from the corner
        also reach the directions its own faces shadow inside them)

    Raises
    ------
    ParamError
        Naming the parameter whose value is impossible.
    """

    order: int = 5
    mode: str = "shadowed"
    samples: int = 256
    bounces: int | None = None
    tolerance: float | None = None
    seed: int = 0
    refine: Refinement | None = None
    vertex_transfer: str = DEFAULT_VERTEX_TRANSFER

    def __post_init__(self) -> None:
        def put(name, value):
            object.__setattr__(self, name, value)

        put("order", check_order(self.order))
        put("mode", check_mode(self.mode))
        put("samples", positive_int(self.samples, "samples"))
        if self.bounces is not None and self.tolerance is not None:
            raise ParamError("tolerance", "and bounces exclude each other: give one of them")
        if self.bounces is not None:
            put("bounces", nonneg_int(self.bounces, "bounces", MAX_BOUNCES))
        else:
            tol = DEFAULT_TOLERANCE if self.tolerance is None else self.tolerance
            put("tolerance", positive_float(tol, "tolerance"))
        put("seed", check_seed(self.seed))
        if self.refine is not None:
            put("refine", Refinement.of(self.refine))
        put("vertex_transfer", check_vertex_transfer(self.vertex_transfer))

    @property
    def kind(self) -> str:
        """The transfer kind (:mod:`prt.kinds`) this mode produces."""
        return MODE_KIND[self.mode]

    def override(self, **changes: Any) -> TransferSettings:
        """A copy with the given (non-None) values replaced, validated.

        ``bounces`` replaces the tolerance and ``tolerance`` the bounce count: the two
        are alternatives, so giving both is an error. Unknown names are ParamErrors.
        """
        fields = {f.name for f in dataclasses.fields(self)}
        changes = {k: v for k, v in changes.items() if v is not None}
        for name in changes:
            if name not in fields:
                raise ParamError(name, f"is not a transfer setting (one of {', '.join(sorted(fields))})")
        if "bounces" in changes and "tolerance" in changes:
            raise ParamError("tolerance", "and bounces exclude each other: give one of them")
        if "bounces" in changes:
            changes["tolerance"] = None
        elif "tolerance" in changes:
            changes["bounces"] = None
        return dataclasses.replace(self, **changes)

    def describe(self) -> str:
        """A short human description, e.g. ``interreflected, order 5, 256 samples,
        tolerance 0.0001``."""
        text = f"{self.mode}, order {self.order}"
        if self.mode != "unshadowed":
            text += f", {self.samples} samples"
        if self.mode == "interreflected":
            text += (f", {self.bounces} bounces" if self.bounces is not None
                     else f", tolerance {self.tolerance:g}")
        if self.vertex_transfer != DEFAULT_VERTEX_TRANSFER:
            text += f", vertex transfer {self.vertex_transfer}"
        if self.refine is not None:
            text += (f", refined to {self.refine.max_vertices} vertices at most (edge "
                     f"tolerance {self.refine.tolerance:g})")
        return text
