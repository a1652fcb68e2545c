"""The compressed (CPCA) kinds: shading compressed transfer equals shading its
reconstruction, N = D (and one cluster per vertex for glossy matrices) renders exactly
the uncompressed transfer, files round-trip, and bad input is refused in one line."""

import numpy as np
import pytest
from support import unit_sphere
from support.cpca import (
    CAM,
    assert_glossy_shades_as_reconstruction,
    glossy,
    light,
    sample,
    smooth_transfer,
)

from prt.compress.transfer import compress, compress_data
from prt.errors import PrtError
from prt.io import transferfile
from prt.kinds import registry
from prt.render.renderer import Renderer
from prt.shading.shade import prepare, shade


@pytest.mark.parametrize("kind, channels", [("scalar", 1), ("channel", 3)])
@pytest.mark.parametrize("weights", ["float32", "float16"])
def test_shading_compressed_equals_shading_its_reconstruction(kind, channels, weights,
                                                              rng):
    P, _ = unit_sphere(2)
    T = smooth_transfer(P, 3, channels, rng)
    c = compress(T, kind, 6, 3, seed=1, weights=weights)
    assert c.kind == f"cpca_{kind}" and c.weights.dtype == weights
    rec = registry.get(c.kind).decompress(c)
    assert rec.shape == T.shape and 0 < c.relative_error < 0.05
    assert c.error == pytest.approx(float(((rec.astype(np.float64) - T) ** 2).sum()),
                                    rel=1e-3)
    L, albedo = light(3, rng), rng.uniform(0.2, 0.9, (len(P), 3))
    want = shade(rec, L, albedo)
    np.testing.assert_allclose(shade(c, L, albedo), want, rtol=2e-6, atol=1e-6)
    np.testing.assert_allclose(shade(prepare(c), L, albedo), want, rtol=2e-6, atol=1e-6)


@pytest.mark.parametrize("kind, channels", [("scalar", 1), ("channel", 3)])
def test_frames_shade_in_slot_order_as_in_vertex_order(kind, channels, rng):
    """A renderer shades compressed vector transfer in its tiles' slot order (faces
    renumbered, albedo permuted once): the image is the one resolved from the
    vertex-order radiance, bit for bit."""
    P, F = unit_sphere(2)
    T = smooth_transfer(P, 3, channels, rng)
    c = compress(T, kind, 6, 3, seed=1)
    albedo = rng.uniform(0.2, 0.9, (len(P), 3))
    r = Renderer(CAM, P, F, c, albedo, kind=c.kind)
    S = r.transfer.n_slots
    assert r.transfer.slot_of is not None and S > len(P)
    L = light(3, rng)
    frame = r.frame(L)
    assert frame.max() > 0.05
    assert np.array_equal(frame, r.vbuffer.resolve(r.faces, r.vertex_radiance(L).copy()))
    with pytest.raises(PrtError, match=rf"albedo must have shape \({S}, 3\)"):
        shade(r.transfer, L, albedo, slots=True)
    # a kind without an order of its own: slot order is vertex order
    plain = prepare(T, kind)
    assert plain.slot_of is None and plain.n_slots == len(P)
    assert np.array_equal(shade(plain, L, albedo, slots=True), shade(plain, L, albedo))
    with pytest.raises(PrtError, match="slots=True shades a PackedTransfer"):
        shade(T, L, albedo, slots=True)


@pytest.mark.parametrize("kind, channels", [("scalar", 1), ("channel", 3)])
def test_all_components_render_the_uncompressed_image(kind, channels, rng):
    P, F = unit_sphere(2)
    T = smooth_transfer(P, 3, channels, rng)
    c = compress(T, kind, 4, 9 * channels)
    assert c.relative_error < 1e-6
    L, albedo = light(3, rng), np.full((len(P), 3), 0.7)
    want = Renderer(CAM, P, F, T, albedo).frame(L)
    got = Renderer(CAM, P, F, c, albedo, kind=c.kind).frame(L)
    assert want.max() > 0.1
    np.testing.assert_allclose(got, want, rtol=1e-5, atol=1e-6)


@pytest.mark.parametrize("kind, channels", [("glossy", 1), ("glossy_channel", 3)])
@pytest.mark.parametrize("N, E", [(4, None), (None, 0.02)])  # fixed or variable rate
def test_glossy_compressed_renders_as_its_reconstruction(kind, channels, N, E, rng):
    P, F = unit_sphere(2)
    T = glossy(P, 3, channels, rng)
    L, albedo = light(3, rng), np.full((len(P), 3), 0.3)
    c = compress(T, kind, 5, N, seed=2, error=E)
    assert c.kind == f"cpca_{kind}" and c.nbytes < T.nbytes / 2
    if E is not None:
        assert c.matrix.relative_error <= E and c.vector.relative_error <= E
    assert_glossy_shades_as_reconstruction(c, P, F, L, albedo)
    # one cluster per matrix (K = G) and all components of the vector part: exact
    G = T.matrix.shape[0]
    exact = compress(T, kind, G, 3 * channels * 3)
    assert exact.matrix.relative_error < 1e-6 and exact.vector.relative_error < 1e-6
    np.testing.assert_allclose(Renderer(CAM, P, F, exact, albedo, normals=P).frame(L),
                               Renderer(CAM, P, F, T, albedo, normals=P).frame(L),
                               rtol=1e-5, atol=1e-6)


@pytest.mark.parametrize("channels", [1, 3])
def test_files_round_trip_and_refuse_a_second_compression(tmp_path, channels, rng):
    P, F = unit_sphere(1)
    mode = "shadowed" if channels == 1 else "interreflected"
    vec = sample(smooth_transfer(P, 3, channels, rng), mode, 3, P, F)
    gl = sample(glossy(P, 3, channels, rng), mode, 3, P, F,
                "glossy" if channels == 1 else "glossy_channel")
    for data in (vec, gl):
        c = compress_data(data, 3, 2, weights="float16")
        transferfile.save(tmp_path / "c.npz", c)
        r = transferfile.load(tmp_path / "c.npz", scene_hash="ab" * 32)
        assert r.kind == c.kind == "cpca_" + data.kind
        tk = registry.get(r.kind)
        for name, a in tk.to_members(c.coeffs).items():
            assert np.array_equal(a, tk.to_members(r.coeffs)[name]), name
        L = light(3, rng)
        view = P / np.linalg.norm(P, axis=1, keepdims=True) if tk.view_dependent else None
        np.testing.assert_array_equal(shade(r.coeffs, L, r.albedo, kind=r.kind, view=view),
                                      shade(c.coeffs, L, r.albedo, kind=c.kind, view=view))
        with pytest.raises(PrtError, match="already compressed"):
            compress_data(r, 2, 1)
    # a member missing or inconsistent: refused, naming the file
    with np.load(tmp_path / "c.npz") as z:
        members = dict(z)
    members["cpca_clusters"] = np.int64(7)
    np.savez(tmp_path / "bad.npz", **members)
    with pytest.raises(PrtError, match="bad.npz.*disagree"):
        transferfile.load(tmp_path / "bad.npz")


def test_bad_input_is_refused_in_one_line(rng):
    P, _ = unit_sphere(1)
    T = smooth_transfer(P, 3, 1, rng)
    V = len(P)
    cases = [((T, "scalar", 0, 2), "clusters must be an integer >= 1"),
             ((T, "scalar", V + 1, 2), f"clusters must be at most the {V} vertices"),
             ((T, "scalar", 2, 10), r"components must be an integer in \[0, 9\]"),
             ((T, "scalar", 2, -1), r"components must be an integer in \[0, 9\]"),
             ((T, "cpca_scalar", 2, 1), "already compressed")]
    bad = T.copy()
    bad[2, 3] = np.nan
    cases.append(((bad, "scalar", 2, 1), "NaN or Inf"))
    for args, match in cases:
        with pytest.raises(PrtError, match=match) as e:
            compress(*args)
        assert "\n" not in str(e.value)
    with pytest.raises(PrtError, match="cannot be grown"):
        registry.get("cpca_scalar").concat(compress(T, "scalar", 2, 1),
                                           compress(T, "scalar", 2, 1))


def test_cluster_indices_are_stored_in_the_narrowest_unsigned_type():
    from prt.kinds.cpca_rows import index_dtype

    assert [index_dtype(K) for K in (1, 256, 257, 65536, 65537)] == [
        np.uint8, np.uint8, np.uint16, np.uint16, np.uint32]
