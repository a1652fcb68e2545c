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

import dataclasses
import math
from dataclasses import dataclass

from prt.errors import ParamError

#: Transfer modes (estimators) and the transfer kind (:mod:`prt.kinds`) each produces.
MODE_KIND = {"unshadowed": "scalar", "shadowed": "scalar", "interreflected": "channel"}
MODES = tuple(MODE_KIND)

#: Largest Phong exponent of a glossy material: such a lobe is ~1 degree wide, far
#: sharper than any order <= MAX_ORDER resolves (the precompute warns which order would
#: hold a lobe), and the SH lobe tables grow like its square root.
MAX_EXPONENT = 1e4

#: Environment map layouts (docs/CONVENTIONS.md).
LAYOUTS = ("latlong", "angular")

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


def positive_int(value, param, limit=None):
    """``value`` as an int >= 1 (and <= ``limit``); ParamError naming ``param``."""
    return _int_in(value, param, 1, limit)


def nonneg_int(value, param, limit=None):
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


def positive_float(value, param, limit=None):
    """``value`` as a finite float > 0 (and <= ``limit``); ParamError naming ``param``."""
    what = "a positive number" if limit is None else f"a number in (0, {limit:g}]"
    try:
        v = float(value) if not isinstance(value, bool) else math.nan
    except (TypeError, ValueError, OverflowError):
        v = math.nan
    if not (v > 0.0 and math.isfinite(v)) or (limit is not None and v > limit):
        raise ParamError(param, f"must be {what}, got {value!r}")
    return v


def check_order(order, param="order") -> int:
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


def check_seed(seed, param="seed"):
    """A seed: an integer in [0, 2**63)."""
    return nonneg_int(seed, param, MAX_SEED)


def check_mode(mode, param="mode"):
    if mode not in MODE_KIND:
        raise ParamError(param, f"must be one of {', '.join(MODES)}, got {mode!r}")
    return mode


def check_layout(layout, param="layout"):
    if layout not in LAYOUTS:
        raise ParamError(param, f"must be one of {', '.join(LAYOUTS)}, got {layout!r}")
    return layout


# ---------------------------------------------------------------- transfer settings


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

    def __post_init__(self):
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

    @property
    def kind(self) -> str:
        """The transfer kind (:mod:`prt.kinds`) this mode produces."""
        return MODE_KIND[self.mode]

    def override(self, **changes):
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
        return text
