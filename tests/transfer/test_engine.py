"""prt.transfer's machinery: determinism (seed, threads, chunking), checkpoint/resume,
the numba kernels against their Python versions, ray offsets, and bad input."""

import numpy as np
import pytest
import trimesh
from support import interrupt_after, scene_mesh

from prt.errors import PrtError
from prt.geometry import mesh as meshmod
from prt.geometry import rays
from prt.settings import TransferSettings
from prt.transfer import bounce, estimators, sampler
from prt.transfer import compute as transfer


@pytest.fixture(scope="module")
def scene():
    """A sphere on a plane: self-shadowing, contact shadows and bounce hits."""
    s = trimesh.creation.icosphere(2)
    pv, pf = meshmod.ground_plane([0, 0, 0], [4, 4], 10)
    return scene_mesh([(s.vertices + [0, 1, 0], s.faces, [0.8, 0.5, 0.2], False),
                       (pv, pf, [0.7, 0.7, 0.7], False)])


@pytest.mark.parametrize("mode", ["shadowed", "interreflected"])
def test_same_seed_same_bytes_whatever_threads_or_chunks(scene, mode):
    st = TransferSettings(order=3, mode=mode, samples=32, bounces=2, seed=9)
    a = transfer.compute(scene, st, threads=2).coeffs
    b = transfer.compute(scene, st, threads=1).coeffs
    c = transfer.compute(scene, st, threads=2, chunk_rays=32 * 7).coeffs
    assert a.tobytes() == b.tobytes() == c.tobytes()
    d = transfer.compute(scene, st.override(seed=10), threads=2).coeffs
    assert not np.array_equal(a, d)
    # different seeds differ only by sampling noise
    assert np.max(np.abs(a - d)) < 0.5


@pytest.mark.parametrize("mode", ["shadowed", "interreflected"])
def test_both_ray_paths_give_the_same_bytes(scene, mode, monkeypatch):
    """PRT_RAYS=packet and PRT_RAYS=embreex: the same transfer, bit for bit; the
    per-process scene cache follows the variable (issue 18)."""
    st = TransferSettings(order=3, mode=mode, samples=64, bounces=2, seed=4)
    out = {}
    for path in ("embreex", "packet"):
        monkeypatch.setenv("PRT_RAYS", path)
        out[path] = transfer.compute(scene, st, threads=2).coeffs
        assert next(iter(estimators._SCENES.values())).path == path
    assert out["packet"].tobytes() == out["embreex"].tobytes()
    assert 0 < np.count_nonzero(out["packet"])


@pytest.mark.parametrize("mode", ["shadowed", "interreflected"])
def test_interrupted_run_resumes_to_identical_result(scene, mode, tmp_path):
    st = TransferSettings(order=3, mode=mode, samples=32, bounces=2, seed=4)
    kw = dict(chunk_rays=32 * 40)
    full = transfer.compute(scene, st, **kw)
    ck = tmp_path / "out.npz.partial"
    with pytest.raises(KeyboardInterrupt):
        transfer.compute(scene, st, checkpoint=ck, progress=interrupt_after(2), **kw)
    saved = sorted(ck.glob("chunk_*.npz"))
    saved_vertices = sum(np.load(f)["T"].shape[0] for f in saved)
    assert len(saved) >= 2 and saved_vertices < len(scene.positions)
    done = []
    res = transfer.compute(scene, st, checkpoint=ck, resume=True, progress=done.append, **kw)
    assert res.coeffs.tobytes() == full.coeffs.tobytes()
    # finished chunks were not recomputed, and progress still adds up to every ray
    assert res.rays == full.rays - saved_vertices * 32
    assert sum(done) == full.rays
    assert not ck.exists()  # removed on success


def test_resume_ignores_a_checkpoint_of_another_job(scene, tmp_path):
    ck = tmp_path / "ck"
    st = TransferSettings(order=2, mode="shadowed", samples=16, seed=1)
    kw = dict(chunk_rays=16 * 50)
    with pytest.raises(KeyboardInterrupt):
        transfer.compute(scene, st, checkpoint=ck, progress=interrupt_after(1), **kw)
    st2 = st.override(seed=2)
    other = transfer.compute(scene, st2, checkpoint=ck, resume=True, **kw)
    assert other.coeffs.tobytes() == transfer.compute(scene, st2, **kw).coeffs.tobytes()


def test_unshadowed_mode_is_the_closed_form(scene):
    res = transfer.compute(scene, TransferSettings(order=4, mode="unshadowed"))
    np.testing.assert_array_equal(res.coeffs,
                                  sampler.unshadowed(scene.normals, 4).astype(np.float32))
    assert res.rays == 0 and res.coeffs.dtype == np.float32


def test_ray_offsets_scale_with_the_scene():
    P = np.array([[0, 0, 0], [1, 2, 2.0]])
    np.testing.assert_allclose(rays.ray_offsets(P), 3e-5)
    far = P + 1e6  # tiny object far from the origin: the float32 floor takes over
    eps = rays.ray_offsets(far)
    spacing = np.spacing(np.float32(1e6 + 2))
    assert np.all(eps >= 32 * spacing)


def test_cast_order_is_a_coherent_permutation_undone_exactly():
    """Rays are cast along a Morton curve of each base set (issue 18) and come back to
    base order exactly: the directions of consecutive rays are far closer than in
    lattice order, and ray b*S + c of vertex b is base direction cast[J[b], c] (the
    uniform sets' own order for glossy vertices)."""
    smp = sampler.Sampler(256, 3)
    for base, cast in ((smp.base, smp.cast), (smp.ubase, smp.ucast)):
        assert cast.shape == base.shape[:2]
        assert all(np.array_equal(np.sort(c), np.arange(256)) for c in cast)
        step = lambda d: np.mean(np.linalg.norm(np.diff(d, axis=0), axis=1))  # noqa: E731
        lattice = np.mean([step(b) for b in base])
        coherent = np.mean([step(b[c]) for b, c in zip(base, cast, strict=True)])
        assert coherent < 0.25 * lattice
    # the ray kernel reads the sets already permuted: exactly base[j, cast[j]]
    for cb, base, cast in ((smp.cbase, smp.base, smp.cast), (smp.ucbase, smp.ubase, smp.ucast)):
        assert cb.flags.c_contiguous
        assert all(np.array_equal(cb[j], base[j][cast[j]]) for j in range(len(base)))
    N = np.tile([0.0, 0.0, 1.0], (4, 1))
    glossy = np.array([False, True, False, True])
    O, D, R, J = smp.rays(np.zeros((4, 3)), N, np.zeros(4), 0, 4, 1, glossy)
    back = smp.to_base_order(D, J, glossy)
    for b in range(4):
        base, cast = (smp.ubase, smp.ucast) if glossy[b] else (smp.base, smp.cast)
        want = base[J[b]] @ R[b].T
        np.testing.assert_allclose(back[b * 256:(b + 1) * 256], want, atol=1e-6)
        np.testing.assert_allclose(D[b * 256:(b + 1) * 256], want[cast[J[b]]], atol=1e-6)
    flags = np.arange(4 * 256) % 7 == 0
    got = smp.to_base_order(flags, J, glossy)
    for b in range(4):
        cast = smp.ucast if glossy[b] else smp.cast
        assert np.array_equal(got[b * 256 + cast[J[b]]], flags[b * 256:(b + 1) * 256])


def test_kernels_match_their_python_versions(scene):
    smp = sampler.Sampler(8, 3)
    P, N = scene.positions, scene.normals
    eps = rays.ray_offsets(P)
    glossy = np.arange(P.shape[0]) % 2 == 0  # both kinds of vertex in the range
    args = (P, N, eps, 3, 7, smp.cbase, smp.ucbase, glossy, 5)
    outs = [[np.empty((32, 3), np.float32), np.empty((32, 3), np.float32),
             np.empty((4, 3, 3)), np.empty(4, np.int64)] for _ in range(2)]
    sampler._rays_kernel(*args, *outs[0])
    sampler._rays_kernel.py_func(*args, *outs[1])
    for a, b in zip(*outs, strict=True):
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-7)
    O, D, R, J = outs[0]
    # 0/1 visibility of the point, and fractional face-limit visibility
    free = np.where(np.arange(32) % 3 != 0, 1.0, 0.0)
    frac = free * np.linspace(0.2, 1.0, 32)
    point = free
    nb = np.ascontiguousarray(N[3:7])
    for control, free in ((True, point), (False, point), (True, frac), (False, frac)):
        o1, o2 = np.empty((4, 9)), np.empty((4, 9))
        sampler._project_kernel(free, smp.base, J, R, nb, smp.lam, control, 3, 0.4, o1)
        sampler._project_kernel.py_func(free, smp.base, J, R, nb, smp.lam, control, 3, 0.4,
                                         o2)
        np.testing.assert_allclose(o1, o2, rtol=0, atol=1e-14)
    prim = np.array([-1, 0, 5, 2] * 8, np.int32)
    u = np.full(32, 0.25, np.float32)
    v = np.full(32, 0.5, np.float32)
    fn = np.cross(P[scene.faces[:, 1]] - P[scene.faces[:, 0]],
                  P[scene.faces[:, 2]] - P[scene.faces[:, 0]])
    twin = np.full(len(scene.faces), -1, np.int64)  # no twins: back hits gather nothing
    res = []
    for k in (estimators._hit_rows_kernel, estimators._hit_rows_kernel.py_func):
        ip, c, w = np.empty(5, np.int64), np.empty(96, np.int32), np.empty(96)
        slot = np.full(len(P), -1, np.int64)
        W = np.where(np.arange(32) % 5 == 0, 0.75, 1.0)  # face-limit shares to the vertex
        nnz = k(prim, u, v, D, scene.faces, fn, twin, np.full(32, 1.0 / 8), W, 3, slot, ip,
                c, w)
        assert np.all(slot == -1)  # the workspace is left clean for the next chunk
        res.append((ip.copy(), c[:nnz].copy(), w[:nnz].copy()))
    for a, b in zip(*res, strict=True):
        np.testing.assert_array_equal(a, b)
    ip, c, w = res[0]
    assert np.all(np.diff(ip) >= 0) and np.all(w > 0) and w.sum() <= 4 * 1.0 + 1e-12
    # one bounce of 2 coefficients x 3 channels, channel 1 inactive
    V = len(P)
    rng = np.random.default_rng(1)
    rho, T0 = rng.random((V, 3)), rng.normal(size=(V, 2))
    active = np.array([True, False, True])
    ipv = np.r_[ip, np.full(V - 4, ip[-1])]  # rows for 4 vertices: a V x V operator
    outs = []
    for init, kern in ((bounce._bounce_init_kernel, bounce._bounce_kernel),
                       (bounce._bounce_init_kernel.py_func, bounce._bounce_kernel.py_func)):
        tot, lit, nxt, peak = (np.empty((V, 6)), np.empty((V, 6)), np.empty((V, 6)),
                               np.empty((V, 2, 3)))
        init(T0, rho, tot, lit)
        kern(ipv, c.astype(np.int32), w.astype(np.float32), lit, rho, active, tot, nxt, peak,
             np.arange(V))
        outs.append((tot, nxt, peak))
    for a, b in zip(*outs, strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-15)
    # against dense numpy: B (rho T0) per channel
    Bd = np.zeros((4, V))
    for r in range(4):
        for e in range(ip[r], ip[r + 1]):
            Bd[r, c[e]] += np.float32(w[e])
    tot, nxt, peak = outs[0]
    for ch in range(3):
        cur = Bd @ (rho[:, ch:ch + 1] * T0)
        want = T0[:4] + cur if active[ch] else T0[:4]
        np.testing.assert_allclose(tot[:4, ch::3], want, rtol=1e-12, atol=1e-15)
        want_next = rho[:4, ch:ch + 1] * cur if active[ch] else 0.0 * cur
        np.testing.assert_allclose(nxt[:4, ch::3], want_next, rtol=1e-12, atol=1e-15)


@pytest.mark.parametrize(("kw", "match"), [
    ({"samples": -4}, "samples"), ({"samples": 0}, "samples"), ({"samples": 2.5}, "samples"),
    ({"mode": "ambient"}, "mode"), ({"order": 0}, "order"), ({"bounces": -1}, "bounces"),
    ({"tolerance": 0.0}, "tolerance"), ({"seed": -1}, "seed"), ({"threads": 0}, "threads"),
])
def test_bad_settings(scene, kw, match):
    kw = {"samples": 8, **kw}
    threads = kw.pop("threads", None)
    with pytest.raises(PrtError, match=match):
        transfer.compute(scene, TransferSettings(**kw), threads=threads)


def test_bad_mesh_arrays(scene):
    bad = scene_mesh([(np.eye(3), np.array([[0, 1, 2]]), [0.5] * 3, False)])
    bad.positions = bad.positions.copy()
    bad.positions[0, 0] = np.nan
    with pytest.raises(PrtError, match="NaN"):
        transfer.compute(bad, TransferSettings(samples=4))
    bad = scene_mesh([(np.eye(3), np.array([[0, 1, 2]]), [0.5] * 3, False)])
    bad.normals = bad.normals * 2
    with pytest.raises(PrtError, match="unit"):
        transfer.compute(bad, TransferSettings(samples=4))
