"""An independent real-SH formula, used only as a test oracle.

Direct closed form (no recurrence shared with prt.sh): the associated Legendre function
from the explicit finite sum P_l^m(t) = (1 - t^2)^(m/2) * d^m/dt^m P_l(t), with P_l from
numpy's Legendre class, normalised with exact factorials. Pinned to the nine constants
of CONVENTIONS.md in tests/sh/test_basis.py before prt.sh is compared with it.
"""

import math

import numpy as np
from numpy.polynomial import legendre as L


def real_sh(l, m, dirs):
    x, y, z = np.asarray(dirs, dtype=np.float64).T
    am = abs(m)
    coef = np.zeros(l + 1)
    coef[l] = 1.0
    dP = L.legder(coef, am) if am else coef  # d^m/dt^m P_l in the Legendre basis
    sin_t = np.sqrt(np.maximum(0.0, 1.0 - z * z))
    P = sin_t ** am * L.legval(z, dP)  # no Condon-Shortley phase
    K = math.sqrt((2 * l + 1) / (4 * math.pi) * math.factorial(l - am) / math.factorial(l + am))
    phi = np.arctan2(y, x)
    if m > 0:
        return math.sqrt(2.0) * K * np.cos(m * phi) * P
    if m < 0:
        return math.sqrt(2.0) * K * np.sin(am * phi) * P
    return K * P


def real_sh_all(order, dirs):
    cols = [real_sh(l, m, dirs) for l in range(order) for m in range(-l, l + 1)]
    return np.stack(cols, axis=1)

