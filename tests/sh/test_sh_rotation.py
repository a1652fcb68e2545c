"""prt.sh.rotation: the SH rotation matrices D(R) (block diagonal, orthogonal, a group
homomorphism) equal re-projection of the rotated function and move lighting as
CONVENTIONS.md says."""

import numpy as np
from support import gauss_sphere, random_dirs, random_quat

from prt import sh
from prt.geometry import rotation as rot
from prt.sh import rotation as shrot
from prt.sh import zonal


def test_sh_rotation_orthogonal_block_diagonal(rng):
    n = 12
    D = sh.rotation_matrix(random_quat(rng), n)
    np.testing.assert_allclose(D @ D.T, np.eye(n * n), atol=1e-12)
    mask = np.zeros_like(D, dtype=bool)
    for l in range(n):
        mask[l * l:(l + 1) ** 2, l * l:(l + 1) ** 2] = True
    assert np.all(D[~mask] == 0.0)


def test_sh_rotation_band1_is_the_permuted_matrix(rng):
    q = random_quat(rng)
    R = rot.quat_to_matrix(q)
    p = [1, 2, 0]  # band 1 is (y, z, x)
    np.testing.assert_allclose(sh.rotation_matrix(q, 2)[1:, 1:], R[np.ix_(p, p)], atol=1e-15)
    np.testing.assert_allclose(sh.rotation_matrix(R, 6), sh.rotation_matrix(q, 6), atol=1e-14)


def test_sh_rotation_homomorphism(rng):
    q1, q2 = random_quat(rng), random_quat(rng)
    n = 10
    D12 = sh.rotation_matrix(rot.quat_mul(q1, q2), n)
    np.testing.assert_allclose(D12, sh.rotation_matrix(q1, n) @ sh.rotation_matrix(q2, n),
                               atol=1e-12)


def test_sh_rotation_equals_reprojection_order10(rng):
    """D c equals re-projecting w -> f(R^-1 w) with an exact quadrature, to 1e-10."""
    n = 10
    c = rng.normal(size=n * n)
    q = random_quat(rng)
    R = rot.quat_to_matrix(q)
    d, w = gauss_sphere(n + 1, 2 * n + 1)
    f_rot = sh.evaluate(d @ R, n) @ c  # f(R^-1 w): rows of d @ R are R^T w = R^-1 w
    proj = sh.evaluate(d, n).T @ (w * f_rot)
    np.testing.assert_allclose(sh.rotation_matrix(q, n) @ c, proj, atol=1e-10)
    np.testing.assert_allclose(shrot.rotate(c, q), proj, atol=1e-10)
    C3 = rng.normal(size=(n * n, 3))
    np.testing.assert_allclose(shrot.rotate(C3, q), sh.rotation_matrix(q, n) @ C3, atol=1e-12)


def test_bright_spot_moves_toward_R_d(rng):
    """CONVENTIONS.md: rotating lighting by R moves a spot toward d to R d."""
    n = 8
    lam = zonal.disc(n, 0.3)
    d = random_dirs(rng, 1)[0]
    q = random_quat(rng)
    moved = shrot.rotate(zonal.directional(lam, d), q)
    np.testing.assert_allclose(moved, zonal.directional(lam, rot.quat_rotate(q, d)), atol=1e-12)


def test_rotation_high_order_stays_orthogonal(rng):
    D = sh.rotation_matrix(random_quat(rng), 30)
    assert np.abs(D @ D.T - np.eye(900)).max() < 1e-9
