"""The one place numba kernels are configured.

Every kernel in prt is decorated with :data:`jit` (serial) or :data:`pjit` (parallel,
for ``prange`` loops). Kernels only do arithmetic: no raising, no I/O; the public
wrappers around them validate input. ``PRT_NUMBA_CACHE=0`` turns the on-disk cache off.
"""

import os

import numba

CACHE = os.environ.get("PRT_NUMBA_CACHE", "1") != "0"

jit = numba.njit(cache=CACHE, nogil=True, fastmath=False)
pjit = numba.njit(cache=CACHE, nogil=True, fastmath=False, parallel=True)
