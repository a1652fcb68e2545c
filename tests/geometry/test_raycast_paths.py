"""prt.geometry.raycast's two paths (PRT_RAYS = packet | embreex) against each other on
random and adversarial rays, the Embree binding's load checks, and refusal of bad input
before any call into C (and without crashing the interpreter)."""

import subprocess
import sys
import textwrap

import numpy as np
import pytest
from support import ray_stress_mesh

from prt.errors import PrtError
from prt.geometry import embree, raycast
from prt.geometry.raycast import RayScene


@pytest.fixture(scope="module")
def scenes():
    v, f = ray_stress_mesh()
    return v, f, RayScene(v, f, path="packet"), RayScene(v, f, path="embreex")


def _adversarial(v, f, rng):
    """Rays that stress a tracer: through edges and vertices, from exactly on a surface,
    grazing and parallel to faces, and along axes."""
    tri = v[f]
    o, d = [], []
    # through vertices and through points of shared edges, from outside and inside
    for src in (np.array([0.1, -0.2, 5.0]), np.array([0.01, 0.02, -0.03])):
        t = rng.random((len(f), 1))
        for p in (tri[:, 0], tri[:, 0] * (1 - t) + tri[:, 1] * t, tri[:, 1] * (1 - t) + tri[:, 2] * t):
            o.append(np.broadcast_to(src, p.shape))
            d.append(p - src)
    # from exactly on a surface (a point of each face), in random directions
    w = rng.dirichlet((1, 1, 1), len(f))
    p = np.einsum("fk,fkc->fc", w, tri)
    o.append(p)
    d.append(rng.normal(size=p.shape))
    # grazing: in the plane of each face through its centroid, and a hair above it
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    c = tri.mean(axis=1)
    along = tri[:, 1] - tri[:, 0]
    for lift in (0.0, 1e-7, -1e-7, 1e-3):
        o.append(c + lift * n - 3 * along)
        d.append(along)
    # parallel to the floor and the box's faces, along the axes, at face heights
    for z in (-1.0, 1.0, 1.8, 1.4 - 0.4):
        q = np.c_[rng.uniform(-3, 3, (50, 2)), np.full(50, z)]
        o.append(q)
        d.append(np.tile([1.0, 0.0, 0.0], (50, 1)))
    return np.vstack(o), np.vstack(d)


def _assert_same(v, f, a, b, d, o):
    """Hits of the two paths agree: the same misses; the same primitive, u, v, t except
    on exact ties (a ray through a shared edge or vertex meets both faces at one t),
    where the two hit points must coincide."""
    assert np.array_equal(a.prim < 0, b.prim < 0)
    same = a.prim == b.prim
    hit = a.prim >= 0
    for x, y in ((a.u, b.u), (a.v, b.v), (a.t, b.t)):
        np.testing.assert_array_equal(x[same], y[same])
    tie = hit & ~same
    assert tie.sum() <= max(3, hit.sum() // 100)
    np.testing.assert_allclose(a.t[tie], b.t[tie], rtol=1e-6, atol=1e-6)

    def point(h):
        tri = v[f[h.prim[tie]]]
        return ((1 - h.u[tie] - h.v[tie])[:, None] * tri[:, 0] + h.u[tie][:, None] * tri[:, 1]
                + h.v[tie][:, None] * tri[:, 2])

    np.testing.assert_allclose(point(a), point(b), atol=1e-5)


@pytest.mark.parametrize("kind", ["random", "adversarial"])
def test_paths_agree(scenes, rng, kind):
    v, f, packet, emb = scenes
    if kind == "random":
        n = 30_000
        o = rng.uniform(-3, 3, (n, 3))
        d = rng.normal(size=(n, 3))
        # a third of the rays share one origin per 64 (like a vertex's hemisphere)
        o[: n // 3] = np.repeat(o[: n // 3 // 64 + 1], 64, axis=0)[: n // 3]
    else:
        o, d = _adversarial(v, f, rng)
    occ_p, occ_e = packet.occluded(o, d), emb.occluded(o, d)
    assert np.array_equal(occ_p, occ_e)
    assert 0.05 < occ_p.mean() < 0.95  # the rays test both outcomes
    tfar = rng.uniform(0, 4, len(o))
    assert np.array_equal(packet.occluded(o, d, tfar=tfar), emb.occluded(o, d, tfar=tfar))
    hp, he = packet.intersect(o, d), emb.intersect(o, d)
    _assert_same(v, f, hp, he, d, o)
    # the any-hit and closest-hit answers are consistent
    assert np.array_equal(hp.prim >= 0, occ_p)
    # threaded and serial packet casts agree exactly
    hs = packet.intersect(o, d, parallel=False)
    assert np.array_equal(hs.prim, hp.prim) and np.array_equal(hs.t, hp.t)


@pytest.mark.parametrize("K", embree.PACKET_WIDTHS)
def test_every_packet_width_answers_as_embreex(scenes, rng, K, monkeypatch):
    """The packet path at each width Embree offers (whichever widths() picks for this
    CPU): the same occlusion booleans as embreex, and the same hits, on random rays
    (some sharing an origin, as a vertex's do) and adversarial ones, with tails."""
    v, f, packet, emb = scenes
    monkeypatch.setattr(packet._paths, "_widths", (K, K))
    ar, ad = _adversarial(v, f, rng)
    o = np.vstack([np.repeat(rng.uniform(-3, 3, (40, 3)), 64, axis=0), ar])[:-3]
    d = np.vstack([rng.normal(size=(40 * 64, 3)), ad])[:-3]
    tfar = rng.uniform(0, 4, len(o))
    occ = packet.occluded(o, d)
    assert np.array_equal(occ, emb.occluded(o, d)) and 0.05 < occ.mean() < 0.95
    assert np.array_equal(packet.occluded(o, d, tfar=tfar), emb.occluded(o, d, tfar=tfar))
    _assert_same(v, f, packet.intersect(o, d), emb.intersect(o, d), d, o)


def test_widths_are_native_packets():
    """widths() takes Embree's widest native packet for OCCLUDED (4, 8 or 16), and at
    most MAX_INTERSECT_WIDTH for INTERSECT."""
    occ, isect = embree.widths()
    lib = embree.library()
    dev = embree._device_locked()
    native = [k for k in embree.PACKET_WIDTHS
              if lib.rtcGetDeviceProperty(dev, embree._PROPERTY_NATIVE_RAY[k]) == 1]
    assert native and occ == max(native) in embree.PACKET_WIDTHS
    assert isect == min(occ, embree.MAX_INTERSECT_WIDTH)


def test_packet_tails_and_lanes(scenes, rng):
    """Every ray count around the packet widths gives the answers of one-ray calls."""
    _, _, packet, emb = scenes
    o = rng.uniform(-3, 3, (40, 3))
    d = rng.normal(size=(40, 3))
    for n in (0, 1, 7, 8, 9, 15, 16, 17, 33):
        assert np.array_equal(packet.occluded(o[:n], d[:n]), emb.occluded(o[:n], d[:n]))
        assert np.array_equal(packet.intersect(o[:n], d[:n]).prim,
                              emb.intersect(o[:n], d[:n]).prim)


def test_packet_state_does_not_leak_between_packets(scenes, rng):
    """The kernels write the constant words of a packet once per call and reload only
    the rays: a lane's answer must not depend on the packet before it. Rays alternate
    hit / miss (and short / unbounded tfar) from packet to packet, lane by lane; one call
    over all of them must equal each ray cast alone and embreex, bit for bit."""
    v, f, packet, emb = scenes
    K = max(embree.widths())
    n = 8 * K + 5  # full packets of both widths and a partial one
    hit = (np.arange(n) // embree.widths()[1] + np.arange(n)) % 2 == 0
    target = v[f[rng.integers(0, len(f), n)]].mean(axis=1)  # face centroids
    o = np.where(hit[:, None], np.array([0.05, -0.1, 6.0]), np.array([0.0, 0.0, 9.0]))
    d = np.where(hit[:, None], target - o, rng.normal(size=(n, 3)) * [1, 1, 0] + [0, 0, 1])
    tfar = np.where(np.arange(n) % 3 == 0, 0.5, np.inf)  # short rays stop before any face
    whole = packet.occluded(o, d, tfar=tfar, parallel=False)
    alone = np.array([packet.occluded(o[i:i + 1], d[i:i + 1], tfar=tfar[i:i + 1])[0]
                      for i in range(n)])
    assert np.array_equal(whole, alone)
    assert np.array_equal(whole, emb.occluded(o, d, tfar=tfar))
    assert whole.sum() == np.count_nonzero(hit & (tfar > 1))  # both outcomes occur
    hw = packet.intersect(o, d, parallel=False)
    he = emb.intersect(o, d)
    assert np.array_equal(hw.prim >= 0, hit)
    for i in range(n):
        h1 = packet.intersect(o[i:i + 1], d[i:i + 1])
        for x, y, z in ((hw.prim, h1.prim, he.prim), (hw.u, h1.u, he.u), (hw.v, h1.v, he.v),
                        (hw.t, h1.t, he.t)):
            assert x[i] == y[0] == z[i] or (np.isinf(x[i]) and np.isinf(y[0]) and np.isinf(z[i]))


def test_path_selection(monkeypatch):
    v, f = ray_stress_mesh()
    monkeypatch.setenv("PRT_RAYS", "embreex")
    assert RayScene(v, f).path == "embreex"
    monkeypatch.setenv("PRT_RAYS", "packet")
    assert RayScene(v, f).path == "packet"
    monkeypatch.delenv("PRT_RAYS")
    assert RayScene(v, f).path == "packet" == raycast.ray_path()
    monkeypatch.setenv("PRT_RAYS", "optix")
    with pytest.raises(PrtError, match="PRT_RAYS must be one of packet, embreex, got 'optix'"):
        RayScene(v, f)


def test_kernels_release_the_gil():
    for k in (embree.occluded_kernel, embree.intersect_kernel):
        assert k.targetoptions["nogil"] is True


BAD_SCENES = [
    (np.zeros((3, 3)), np.zeros((0, 3), int), "shape"),  # no triangles
    (np.zeros((0, 3)), np.zeros((1, 3), int), "shape"),
    (np.array([[0, 0, 0], [1, 0, np.nan], [0, 1, 0]]), [[0, 1, 2]], "NaN"),
    (np.array([[0, 0, 0], [1e39, 0, 0], [0, 1, 0]]), [[0, 1, 2]], "float32"),
    (np.eye(3), [[0, 1, 3]], r"\[0, 3\)"),
    (np.eye(3), [[0, -1, 2]], r"\[0, 3\)"),
    (np.eye(3), [[0.0, 1.0, 2.0]], "integer"),
    (np.eye(3).astype(complex), [[0, 1, 2]], "real"),
]


@pytest.mark.parametrize("path", raycast.PATHS)
def test_bad_input_refused_before_c(monkeypatch, path):
    """Every refusal happens before Embree is called: the binding's entry points are
    replaced by traps."""
    def trap(*a, **k):
        raise AssertionError("Embree was called")

    good = RayScene(np.eye(3), [[0, 1, 2]], path=path)
    for name in ("Scene", "occluded_kernel", "intersect_kernel"):
        monkeypatch.setattr(embree, name, trap)
    monkeypatch.setattr(good._paths, "occluded", trap)
    monkeypatch.setattr(good._paths, "intersect", trap)
    for v, f, msg in BAD_SCENES:
        with pytest.raises(PrtError, match=msg):
            RayScene(v, f, path=path)
    o = np.zeros((2, 3))
    d = np.array([[0, 0, 1.0], [0, 0, 0]])
    for q in (good.occluded, good.intersect):
        with pytest.raises(PrtError, match=r"non-zero: 1 rays have direction \(0, 0, 0\), "
                                           r"the first is ray 1"):
            q(o, d)
        with pytest.raises(PrtError, match="NaN/Inf"):
            q(o, np.array([[0, 0, np.inf], [0, 0, 1]]))
        with pytest.raises(PrtError, match="float32"):
            q(np.array([[0, 0, 1e39], [0, 0, 0]]), np.ones((2, 3)))
        with pytest.raises(PrtError, match="shape"):
            q(o, d[:, :2])
        with pytest.raises(PrtError, match="real"):
            q(o.astype(object), d)
    with pytest.raises(PrtError, match=r"shape \(2,\)"):
        good.occluded(o, np.ones((2, 3)), tfar=[1.0, 2.0, 3.0])
    with pytest.raises(PrtError, match="tfar"):
        good.occluded(o, np.ones((2, 3)), tfar=np.nan)


_CRASH_PROBE = r"""
import numpy as np
from prt.errors import PrtError
from prt.geometry.raycast import RayScene
rng = np.random.default_rng(0)
refused = answered = 0
for path in ("packet", "embreex"):
    scenes = [(np.zeros((3, 3)), np.zeros((0, 3), int)), (np.full((3, 3), np.inf), [[0, 1, 2]]),
              (np.eye(3), [[0, 1, 2**40]]), (np.eye(3), [[0, 1]]), (np.eye(3)[:, :2], [[0, 1, 2]]),
              (np.eye(3), np.array([[0, 1, 2]], np.uint64)), ([[1, 2, 3]] * 3, [[0, 1, 2]]),
              (np.eye(3) * 1e30, [[0, 1, 2]]), (np.eye(3)[::-1], np.array([[2, 1, 0, 0]])[:, :3])]
    for v, f in scenes:
        try:
            s = RayScene(v, f, path=path)
            answered += 1
        except PrtError:
            refused += 1
    s = RayScene(np.eye(3), [[0, 1, 2]], path=path)
    rays = [(np.zeros((5, 3)), np.full((5, 3), 1e-45)), (np.zeros((5, 3)), np.full((5, 3), 3e38)),
            (np.full((5, 3), -3e38), np.ones((5, 3))), (np.zeros((0, 3)), np.zeros((0, 3))),
            (np.zeros((4, 3))[::2], np.ones((4, 3))[::2]), (np.zeros((2, 3), np.int64), np.ones((2, 3))),
            (np.zeros((2, 3)), np.zeros((2, 3))), (np.zeros((2, 3)), np.full((2, 3), np.nan)),
            (np.zeros(3), np.ones(3)), (np.zeros((2, 3, 1)), np.ones((2, 3, 1))),
            (rng.normal(size=(10_000, 3)) * 1e6, rng.normal(size=(10_000, 3)) * 1e-20)]
    for o, d in rays:
        for q in (s.occluded, s.intersect, lambda o, d: s.occluded(o, d, tfar=np.inf)):
            try:
                q(o, d)
                answered += 1
            except PrtError:
                refused += 1
print("survived", refused, answered)
"""


def test_bad_input_cannot_crash_the_interpreter():
    """Hostile scenes and rays through both paths in a child process: each is refused with
    PrtError or answered; the interpreter survives (a segfault would end the child)."""
    r = subprocess.run([sys.executable, "-c", textwrap.dedent(_CRASH_PROBE)],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr[-2000:]
    refused, answered = map(int, r.stdout.split()[-2:])
    assert refused >= 2 * 14 and answered >= 2 * 10


def test_library_checks(monkeypatch):
    """The binding names what is wrong: no embreex, no library, too old, a missing
    symbol; and it records the version it loaded."""
    assert embree.version().startswith("4.")
    state = dict(embree._STATE)
    try:
        monkeypatch.setattr(embree.importlib.util, "find_spec", lambda name: None)
        with pytest.raises(PrtError, match="embreex package is not installed"):
            embree.library_path()
        monkeypatch.undo()
        monkeypatch.setattr(embree.glob, "glob", lambda pattern: [])
        with pytest.raises(PrtError, match="no libembree4 library beside embreex"):
            embree.library_path()
        monkeypatch.undo()
        embree._STATE.clear()
        monkeypatch.setattr(embree, "MIN_MINOR", 99)
        with pytest.raises(PrtError, match=r"is version 4\.\d+\.\d+; prt needs 4\.99 or later"):
            embree.library()
        monkeypatch.undo()
        embree._STATE.clear()
        monkeypatch.setitem(embree._SIGNATURES, "rtcNoSuchFunction", (None, []))
        with pytest.raises(PrtError, match="lacks rtcNoSuchFunction"):
            embree.library()
    finally:
        monkeypatch.undo()
        embree._STATE.clear()
        embree._STATE.update(state)
