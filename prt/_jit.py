"""The one place numba kernels are configured.

Every kernel in prt is decorated with :data:`jit` (serial) or :data:`pjit` (parallel,
for ``prange`` loops), compiled without fastmath: every sum runs in a fixed order, so the
packed and plain forms of a transfer agree bit for bit. :data:`pjit_reassoc` lets the
compiler reassociate sums (and contract multiply-adds) so that dot products vectorise;
it is for kernels whose result has no second form to agree with (the per-pixel glossy
sum, :mod:`prt.render.glossy`). NaN and Inf still propagate (no ``nnan``/``ninf``).
Kernels only do arithmetic: no raising, no I/O; the public
wrappers around them validate input. ``PRT_NUMBA_CACHE=0`` turns the on-disk cache off.
"""

import os

import numba

CACHE = os.environ.get("PRT_NUMBA_CACHE", "1") != "0"

jit = numba.njit(cache=CACHE, nogil=True, fastmath=False)
pjit = numba.njit(cache=CACHE, nogil=True, fastmath=False, parallel=True)

#: Reassociation and contraction only: NaN/Inf semantics are kept.
REASSOC = {"reassoc", "contract", "nsz", "arcp"}

pjit_reassoc = numba.njit(cache=CACHE, nogil=True, fastmath=REASSOC, parallel=True)
