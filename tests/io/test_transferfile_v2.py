"""A transfer file written by prt 0.1 (format version 2, no ``kind`` member) still loads,
with the kind of its mode, and holds exactly what the restructured engine computes from
the same scene (tests/data/v2: a double-sided tetrahedron on a ground plane, made by
``prt precompute tetra.toml -o tetra_v2.npz`` at 095cfa9, on a CPU where Embree's SIMD
width is 16; elsewhere its closest hits, and so the interreflected transfer, differ in
the last bits)."""

import numpy as np
from support.paths import DATA

from prt.geometry import embree
from prt.io import scene, transferfile
from prt.transfer.compute import compute

V2 = DATA / "v2"


def test_a_prt_0_1_file_loads_and_matches_a_recompute(tmp_path):
    old = transferfile.load(V2 / "tetra_v2.npz")
    assert old.format_version == 2 and old.kind == "channel" and old.mode == "interreflected"
    assert old.coeffs.shape == (old.positions.shape[0], 4, 3)
    assert old.twins.any and old.twins.n_traced < old.faces.shape[0]  # double-sided
    sc = scene.load(V2 / "tetra.toml")
    assert old.scene_hash == sc.hash
    mesh = sc.build()
    res = compute(mesh, sc.transfer)
    assert res.bounces == old.bounces
    if embree.native_width() == 16:  # the SIMD width prt 0.1 ran at: bit for bit
        assert res.coeffs.tobytes() == old.coeffs.tobytes()
    else:  # Embree's closest hits differ in their last bits (tools/transfer_digests.py)
        np.testing.assert_allclose(res.coeffs, old.coeffs, rtol=0, atol=2e-7)
        assert np.count_nonzero(res.coeffs != old.coeffs) <= old.coeffs.size // 20
    np.testing.assert_array_equal(mesh.twins.face_twin, old.twins.face_twin)
    # written again, it is a version-3 file with its kind, and reads back the same
    transferfile.save(tmp_path / "v3.npz", old)
    new = transferfile.load(tmp_path / "v3.npz", scene_hash=sc.hash)
    assert new.format_version == 3 and new.kind == "channel"
    assert new.coeffs.tobytes() == old.coeffs.tobytes()
