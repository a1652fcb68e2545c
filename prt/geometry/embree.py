"""The ctypes binding of Embree 4's packet interface: the library the embreex wheel ships.

embreex casts one ray per ``rtcOccluded1`` / ``rtcIntersect1`` call from a Cython loop;
this module hands Embree packets (``rtcOccluded4/8/16``, ``rtcIntersect4/8/16``, of the
widths :func:`widths` picks for this CPU) from numba kernels that hold no GIL, so every
thread of a query runs Embree on its own core. Rays are packed in the order
given: callers put rays of one origin and similar direction next to each other (the
precompute casts each vertex's rays along a curve, :func:`prt.transfer.sampler.cast_order`)
and Embree traverses each packet as a bundle.

The library is found next to the installed embreex package (``embreex.libs/`` on Linux,
``embreex/.dylibs`` on macOS): the same file embreex links against, so a process holds
one copy of Embree. It is loaded on first use; its version (``RTC_DEVICE_PROPERTY_VERSION``)
must be 4.x with x >= :data:`MIN_MINOR`, and every symbol used must be present, or
:func:`library` raises a one-line :class:`prt.errors.PrtError`. The kernels reach the C
functions through numba ``ExternalFunction`` declarations whose addresses are registered
with LLVM at load (``llvmlite.binding.add_symbol``), so they stay in numba's on-disk cache.
One Embree device serves each process (a forked child makes its own). Scenes are
committed once and only read afterwards, which Embree allows from any number of threads;
each kernel call has its own packet buffers.

Nothing here validates user input: :mod:`prt.geometry.raycast` does, before any call.

Struct layouts (Embree 4 ``rtcore_ray.h``, SoA, K lanes, one 32-bit word per lane and
field, 64-byte aligned): ``RTCRayK`` is org_x, org_y, org_z, tnear, dir_x,
dir_y, dir_z, time, tfar, mask, id, flags (words 0..12K); ``RTCHitK`` follows it in
``RTCRayHitK`` with Ng_x, Ng_y, Ng_z, u, v, primID, geomID, instID[1], instPrimID[1]
(words 12K..21K). An occluded ray comes back with tfar = -inf; a miss keeps
geomID = ``RTC_INVALID_GEOMETRY_ID``. The valid mask is K int32 of -1 (active) or 0.
"""

from __future__ import annotations

import ctypes
import glob
import importlib.util
import os
import threading
from typing import Any

import numpy as np
from numba import types

from prt._jit import jit
from prt.errors import PrtError

#: The packet widths Embree has functions for (``rtcOccluded4/8/16``, ``rtcIntersect4/8/16``).
PACKET_WIDTHS = (4, 8, 16)
#: The widest INTERSECT packet :func:`widths` picks: closest hits diverge sooner than
#: any-hit rays, and on a CPU with 16-wide SIMD (AVX-512) 8 was the faster (bunny).
MAX_INTERSECT_WIDTH = 8
#: Oldest Embree 4 minor release whose ray structures match the layout above.
MIN_MINOR = 3
_INVALID_ID = 0xFFFFFFFF

# enum values of rtcore_device.h, rtcore_common.h, rtcore_geometry.h, rtcore_buffer.h
_PROPERTY_VERSION = 0
_PROPERTY_NATIVE_RAY = {4: 32, 8: 33, 16: 34}  # RTC_DEVICE_PROPERTY_NATIVE_RAYK_SUPPORTED
_GEOMETRY_TYPE_TRIANGLE = 0
_BUFFER_TYPE_INDEX = 0
_BUFFER_TYPE_VERTEX = 1
_FORMAT_UINT3 = 0x5003
_FORMAT_FLOAT3 = 0x9003
_ERRORS = {1: "unknown error", 2: "invalid argument", 3: "invalid operation",
           4: "out of memory", 5: "unsupported CPU", 6: "cancelled", 7: "level zero error"}

#: BVH build quality of every scene (``RTC_BUILD_QUALITY_*``): MEDIUM, Embree's default
#: and embreex's, so both paths build the same BVH (the same traversal order, so the same
#: winner on exact ties). tools/bench.py (stage ``rays``) pairs LOW and HIGH against it on
#: the bunny (69k faces, CPU time): the build takes ~10 ms, well under a tenth of the
#: trace time of even a 64-rays-per-vertex precompute; LOW builds ~4x faster but traces
#: ~15% slower at 64 and at 4096 rays per vertex, a net loss at both; HIGH builds and
#: traces the same as MEDIUM (ratios 1.00) on this mesh.
BUILD_QUALITY = 1
#: Scene flags (``RTC_SCENE_FLAG_*``): ROBUST (4), embreex's choice (embreex cannot be
#: told otherwise, and both paths must give the same answers). It selects Embree's
#: watertight triangle test: without it ~6% of rays aimed exactly at shared edges of a
#: closed mesh pass between the two triangles (measured on an icosphere), at a gain of
#: 11-19% in OCCLUDED rate on the bunny's precompute rays (tools/embree_ceiling.c, one
#: thread). The precompute casts rays from vertices, whose directions sweep across
#: edges: a leak there is light through a closed surface, not worth the speed.
SCENE_FLAGS = 4

_vp = ctypes.c_void_p
_u32 = ctypes.c_uint32
_SIGNATURES = {  # name: (restype, argtypes)
    "rtcNewDevice": (_vp, [ctypes.c_char_p]),
    "rtcReleaseDevice": (None, [_vp]),
    "rtcGetDeviceProperty": (ctypes.c_ssize_t, [_vp, ctypes.c_int]),
    "rtcGetDeviceError": (ctypes.c_int, [_vp]),
    "rtcGetDeviceLastErrorMessage": (ctypes.c_char_p, [_vp]),
    "rtcNewScene": (_vp, [_vp]),
    "rtcSetSceneBuildQuality": (None, [_vp, ctypes.c_int]),
    "rtcSetSceneFlags": (None, [_vp, ctypes.c_int]),
    "rtcCommitScene": (None, [_vp]),
    "rtcReleaseScene": (None, [_vp]),
    "rtcNewGeometry": (_vp, [_vp, ctypes.c_int]),
    "rtcSetGeometryBuildQuality": (None, [_vp, ctypes.c_int]),
    "rtcSetNewGeometryBuffer": (_vp, [_vp, ctypes.c_int, ctypes.c_uint, ctypes.c_int,
                                      ctypes.c_size_t, ctypes.c_size_t]),
    "rtcCommitGeometry": (None, [_vp]),
    "rtcAttachGeometry": (_u32, [_vp, _vp]),
    "rtcReleaseGeometry": (None, [_vp]),
    **{f"rtc{q}{k}": (None, [_vp, _vp, _vp, _vp])
       for q in ("Occluded", "Intersect") for k in PACKET_WIDTHS},
}
#: The packet functions as the kernels see them: (valid, scene, rays, arguments = NULL).
_PACKET_SIG = types.void(types.voidptr, types.voidptr, types.voidptr, types.voidptr)
_occluded4 = types.ExternalFunction("rtcOccluded4", _PACKET_SIG)
_occluded8 = types.ExternalFunction("rtcOccluded8", _PACKET_SIG)
_occluded16 = types.ExternalFunction("rtcOccluded16", _PACKET_SIG)
_intersect4 = types.ExternalFunction("rtcIntersect4", _PACKET_SIG)
_intersect8 = types.ExternalFunction("rtcIntersect8", _PACKET_SIG)
_intersect16 = types.ExternalFunction("rtcIntersect16", _PACKET_SIG)

_LOCK = threading.Lock()
_STATE: dict[str, Any] = {}  # "lib": the CDLL; "device": (pid, handle); "version": int


def library_path() -> str:
    """Path of the Embree 4 shared library inside the installed embreex wheel."""
    spec = importlib.util.find_spec("embreex")
    if spec is None or not spec.submodule_search_locations:
        raise PrtError("Embree not found: the embreex package is not installed")
    pkg = list(spec.submodule_search_locations)[0]
    site = os.path.dirname(pkg)
    patterns = [os.path.join(site, "embreex.libs", "libembree4*.so*"),
                os.path.join(pkg, ".dylibs", "libembree4*.dylib"),
                os.path.join(site, "embreex.libs", "embree4*.dll")]
    for pattern in patterns:
        found = sorted(glob.glob(pattern))
        if found:
            return found[0]
    raise PrtError(f"Embree not found: no libembree4 library beside embreex in {site}")


def library() -> ctypes.CDLL:
    """The loaded Embree library (ctypes.CDLL), checked and with its symbols registered.

    Raises PrtError when the library cannot be loaded, is not Embree 4.MIN_MINOR or
    later, or lacks a function this module calls.
    """
    with _LOCK:
        lib = _STATE.get("lib")
        if lib is not None:
            return lib
        path = library_path()
        try:
            lib = ctypes.CDLL(path)
        except OSError as e:
            raise PrtError(f"Embree library {path} cannot be loaded: {e}") from None
        for name, (res, args) in _SIGNATURES.items():
            try:
                fn = getattr(lib, name)
            except AttributeError:
                raise PrtError(f"Embree library {path} lacks {name}") from None
            fn.restype, fn.argtypes = res, args
        _STATE["lib"] = lib
        version = lib.rtcGetDeviceProperty(_device_locked(), _PROPERTY_VERSION)
        if version // 10000 != 4 or (version // 100) % 100 < MIN_MINOR:
            del _STATE["lib"]
            raise PrtError(f"Embree library {path} is version {_dotted(version)}; prt "
                           f"needs 4.{MIN_MINOR} or later in the 4.x series")
        _STATE["version"] = version
        import llvmlite.binding as llvm

        for name in _SIGNATURES:
            if name.startswith(("rtcOccluded", "rtcIntersect")):
                llvm.add_symbol(name, ctypes.cast(getattr(lib, name), _vp).value)
        dev = _device_locked()
        native = [k for k in PACKET_WIDTHS
                  if lib.rtcGetDeviceProperty(dev, _PROPERTY_NATIVE_RAY[k]) == 1]
        _STATE["native"] = max(native, default=PACKET_WIDTHS[0])
        return lib


def native_width() -> int:
    """Embree's widest native ray packet on this CPU (4, 8 or 16:
    ``RTC_DEVICE_PROPERTY_NATIVE_RAY{4,8,16}_SUPPORTED``), which tells the SIMD width
    its kernels run at: 8 with AVX2, 16 with AVX-512. Embree's closest-hit barycentrics
    and distances differ in their last bits between the two (its triangle tests run at
    the SIMD width), so results that depend on them bit for bit (the stored transfer
    digests) are per native width."""
    library()
    return int(_STATE["native"])


def widths() -> tuple[int, int]:
    """(OCCLUDED, INTERSECT) rays per packet on this CPU: Embree's widest native packet
    (``RTC_DEVICE_PROPERTY_NATIVE_RAY{4,8,16}_SUPPORTED``: 8 with AVX2, 16 with
    AVX-512), INTERSECT at most :data:`MAX_INTERSECT_WIDTH`. A packet wider than the
    CPU's SIMD is split by Embree into narrower ones: on this project's AVX2 machines
    ``rtcOccluded16`` traced 0.57-0.73x as many rays per second as ``rtcOccluded8``
    (tools/bench.py, stage ``rays``)."""
    native = native_width()
    return native, min(native, MAX_INTERSECT_WIDTH)


def version() -> str:
    """Embree's version as a string, e.g. ``'4.4.0'``."""
    library()
    return _dotted(_STATE["version"])


def _dotted(v):
    return f"{v // 10000}.{(v // 100) % 100}.{v % 100}"


def _device_locked():
    """This process's Embree device (a forked child makes its own); _LOCK held."""
    pid, dev = _STATE.get("device", (None, None))
    if pid != os.getpid():
        dev = _STATE["lib"].rtcNewDevice(None)  # default configuration, as embreex
        if not dev:
            raise PrtError("Embree cannot create a device (unsupported CPU?)")
        _STATE["device"] = (os.getpid(), dev)
    return dev


def _check(lib, dev, what):
    code = lib.rtcGetDeviceError(dev)
    if code:
        msg = lib.rtcGetDeviceLastErrorMessage(dev) or b""
        raise PrtError(f"Embree failed to {what}: {_ERRORS.get(code, code)}"
                       + (f" ({msg.decode(errors='replace')})" if msg else ""))


class Scene:
    """A committed Embree scene of one triangle mesh (its BVH), released on collection.

    Parameters
    ----------
    vertices : (V, 3) float32 C-contiguous, finite
    faces : (F, 3) uint32 or int32 C-contiguous, F > 0, every index in [0, V)
    quality : int, optional, ``RTC_BUILD_QUALITY_*`` (default :data:`BUILD_QUALITY`;
        tools/bench.py compares the others)

    The arrays are copied into Embree's own buffers: the scene does not keep them.
    ``handle`` is the RTCScene pointer (int) the kernels take.
    """

    def __init__(self, vertices: np.ndarray, faces: np.ndarray, quality: int | None = None) -> None:
        quality = BUILD_QUALITY if quality is None else quality
        lib = library()
        with _LOCK:
            dev = _device_locked()
        self._lib = lib
        self.handle = None
        scene = lib.rtcNewScene(dev)
        _check(lib, dev, "create a scene")
        try:
            lib.rtcSetSceneFlags(scene, SCENE_FLAGS)
            lib.rtcSetSceneBuildQuality(scene, quality)
            geom = lib.rtcNewGeometry(dev, _GEOMETRY_TYPE_TRIANGLE)
            _check(lib, dev, "create a triangle geometry")
            try:
                lib.rtcSetGeometryBuildQuality(geom, quality)
                for kind, fmt, arr in ((_BUFFER_TYPE_VERTEX, _FORMAT_FLOAT3, vertices),
                                       (_BUFFER_TYPE_INDEX, _FORMAT_UINT3, faces)):
                    # Embree allocates (and pads) the buffer; copy the rows in
                    ptr = lib.rtcSetNewGeometryBuffer(geom, kind, 0, fmt, 12, arr.shape[0])
                    _check(lib, dev, f"allocate {arr.shape[0]} {'vertices' if kind else 'faces'}")
                    ctypes.memmove(ptr, arr.ctypes.data, arr.nbytes)
                lib.rtcCommitGeometry(geom)
                lib.rtcAttachGeometry(scene, geom)
            finally:
                lib.rtcReleaseGeometry(geom)  # the scene holds its own reference
            lib.rtcCommitScene(scene)  # builds the BVH (on every core, through TBB)
            _check(lib, dev, "build the BVH")
        except BaseException:
            lib.rtcReleaseScene(scene)
            raise
        self.handle = scene

    def __del__(self) -> None:
        if getattr(self, "handle", None):
            self._lib.rtcReleaseScene(self.handle)
            self.handle = None


@jit
def _packet_init(K, buf, valid):
    """The words of the SoA packet ``buf`` (21 K float32, 64-byte aligned) that no ray
    and no Embree call changes, written once per kernel call: tnear = 0 (as embreex:
    callers offset their origins), time 0, mask (every geometry), id, flags; every lane
    valid. Embree writes only tfar (both queries) and the hit words (INTERSECT)."""
    w = buf.view(np.uint32)
    for k in range(K):
        valid[k] = -1
        buf[3 * K + k] = 0.0
        buf[7 * K + k] = 0.0
        w[9 * K + k] = _INVALID_ID
        w[10 * K + k] = k
        w[11 * K + k] = 0


@jit
def _packet(K, s, o, d, tfar, buf, valid):
    """Load rays s..s+K-1 into ``buf`` (set up by :func:`_packet_init`): origin,
    direction and tfar (``tfar`` (N,) or empty for unbounded). A full packet takes
    straight copies (the per-ray cost at 64 rays per vertex is ~7% of Embree's own,
    so no branch per lane); in the last, partial one the lanes past the end are made
    inactive (and hold a finite ray)."""
    n = o.shape[0]
    if s + K <= n:
        for k in range(K):
            buf[k] = o[s + k, 0]
            buf[K + k] = o[s + k, 1]
            buf[2 * K + k] = o[s + k, 2]
            buf[4 * K + k] = d[s + k, 0]
            buf[5 * K + k] = d[s + k, 1]
            buf[6 * K + k] = d[s + k, 2]
        if tfar.shape[0] > 0:
            for k in range(K):
                buf[8 * K + k] = tfar[s + k]
        else:
            for k in range(K):
                buf[8 * K + k] = np.inf
        return
    for k in range(K):
        r = s + k
        live = r < n
        valid[k] = -1 if live else 0
        buf[k] = o[r, 0] if live else 0.0
        buf[K + k] = o[r, 1] if live else 0.0
        buf[2 * K + k] = o[r, 2] if live else 0.0
        buf[4 * K + k] = d[r, 0] if live else 1.0
        buf[5 * K + k] = d[r, 1] if live else 0.0
        buf[6 * K + k] = d[r, 2] if live else 0.0
        buf[8 * K + k] = (tfar[r] if tfar.shape[0] > 0 else np.inf) if live else 0.0


@jit
def _workspace(K):
    """Per-call (so per-thread) buffers: a 64-byte aligned packet of K lanes (numba
    aligns arrays to 16 bytes only) and its valid mask."""
    raw = np.empty(21 * K + 16, dtype=np.float32)
    skip = ((64 - raw.ctypes.data % 64) % 64) // 4
    return raw[skip:skip + 21 * K], np.empty(K, dtype=np.int32)


@jit
def _call(intersect, K, valid, scene, buf):
    """``rtcIntersectK`` (``intersect``) or ``rtcOccludedK`` on the packet ``buf``, K in
    :data:`PACKET_WIDTHS` (one branch per packet: a few cycles against Embree's ~1 us)."""
    v, b = valid.ctypes, buf.ctypes
    if intersect:
        if K == 16:
            _intersect16(v, scene, b, 0)
        elif K == 8:
            _intersect8(v, scene, b, 0)
        else:
            _intersect4(v, scene, b, 0)
    elif K == 16:
        _occluded16(v, scene, b, 0)
    elif K == 8:
        _occluded8(v, scene, b, 0)
    else:
        _occluded4(v, scene, b, 0)


@jit
def occluded_kernel(scene: int, o: np.ndarray, d: np.ndarray, tfar: np.ndarray, out: np.ndarray,
                    K: int) -> None:
    """out[r] = True where ray r (o, d (N, 3) float32, tfar (N,) float32 or empty for
    unbounded) hits a triangle of ``scene`` (RTCScene pointer) with 0 <= t < tfar, in
    packets of K rays (K in :data:`PACKET_WIDTHS`; :func:`widths`)."""
    n = o.shape[0]
    buf, valid = _workspace(K)
    _packet_init(K, buf, valid)
    for s in range(0, n, K):
        _packet(K, s, o, d, tfar, buf, valid)
        _call(False, K, valid, scene, buf)
        for k in range(min(K, n - s)):
            out[s + k] = buf[8 * K + k] == -np.inf


@jit
def intersect_kernel(scene: int, o: np.ndarray, d: np.ndarray, prim: np.ndarray, u: np.ndarray, v: np.ndarray,
                     t: np.ndarray, K: int) -> None:
    """Closest hit (t >= 0) of each ray (o, d (N, 3) float32) against ``scene``: prim
    (N,) int32 (-1 for a miss), u, v, t (N,) float32 (0, 0, inf at a miss), in packets
    of K rays (K in :data:`PACKET_WIDTHS`; :func:`widths`)."""
    n = o.shape[0]
    buf, valid = _workspace(K)
    w = buf.view(np.uint32)
    none = np.empty(0, dtype=np.float32)
    _packet_init(K, buf, valid)
    for s in range(0, n, K):
        _packet(K, s, o, d, none, buf, valid)
        for k in range(K):  # Embree writes these at a hit; a miss must find them invalid
            w[17 * K + k] = _INVALID_ID  # primID
            w[18 * K + k] = _INVALID_ID  # geomID
            w[19 * K + k] = _INVALID_ID  # instID[0]
        _call(True, K, valid, scene, buf)
        for k in range(min(K, n - s)):
            r = s + k
            if w[18 * K + k] == _INVALID_ID:
                prim[r] = -1
                u[r] = 0.0
                v[r] = 0.0
                t[r] = np.inf
            else:
                prim[r] = np.int32(w[17 * K + k])
                u[r] = buf[15 * K + k]
                v[r] = buf[16 * K + k]
                t[r] = buf[8 * K + k]
