"""Chi-square goodness of fit of directions against a pdf on the sphere (Mitsuba's warp
test): count the directions in (z, phi) cells and compare with the cells' exact
probabilities."""

import math

import numpy as np
from scipy import stats


def cell_probabilities(pdf_name, z_edges, n_phi):
    """Exact probability of each (z, phi) cell, (n_z, n_phi), for the pdf
    "uniform_sphere", "uniform_hemisphere" or "cosine" (the cosine hemisphere)."""
    z0, z1 = z_edges[:-1], z_edges[1:]
    if pdf_name == "uniform_sphere":
        p = (z1 - z0) / 2.0
    elif pdf_name == "uniform_hemisphere":
        p = (z1 - z0)
    else:  # cosine: integral of z / pi over the cell = (z1^2 - z0^2) / 2 * dphi / pi
        p = (z1 ** 2 - z0 ** 2)
    return np.repeat(p[:, None] / n_phi, n_phi, axis=1)


def zphi_histogram(d, z_edges, n_phi):
    """Counts of the directions d (N, 3) in the cells between z_edges times n_phi equal
    sectors of phi in [0, 2 pi), (n_z, n_phi)."""
    phi = np.mod(np.arctan2(d[:, 1], d[:, 0]), 2 * math.pi)
    hist, _, _ = np.histogram2d(d[:, 2], phi, bins=[z_edges, np.linspace(0, 2 * math.pi,
                                                                        n_phi + 1)])
    return hist


def chi_square(observed, expected, pool_below=None):
    """(chi2, degrees of freedom, p-value) of observed counts against expected ones (any
    matching shapes). With ``pool_below``, the cells expecting no more than that many
    counts are pooled into one (left out if it expects none)."""
    obs, exp = np.ravel(observed), np.ravel(expected)
    if pool_below is not None:
        ok = exp > pool_below
        obs = np.append(obs[ok], obs[~ok].sum())
        exp = np.append(exp[ok], exp[~ok].sum())
        if exp[-1] == 0:
            obs, exp = obs[:-1], exp[:-1]
    chi2 = float(np.sum((obs - exp) ** 2 / exp))
    dof = obs.size - 1
    return chi2, dof, float(stats.chi2.sf(chi2, dof))
