"""tools/embree_ceiling.c, the bare C packet caller that tools/bench.py (stage ``rays``)
measures prt's packet path against: it must cast the very rays prt casts and find the
same hits, at every width and with one call per ray, or its rate would be the rate of
other work."""

import sys
from pathlib import Path

import numpy as np
import pytest
from support import ray_stress_mesh

from prt.geometry import embree
from prt.geometry.raycast import RayScene

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "tools"))
import bench_rays  # noqa: E402


@pytest.fixture(scope="module")
def ceiling(tmp_path_factory):
    v, f = ray_stress_mesh()
    c = bench_rays.Ceiling(v, f, tmp_path_factory.mktemp("ceiling"))
    if not c.available:
        pytest.skip(c.why)
    return v, f, c


def _rays(n=5000, seed=3):
    rng = np.random.default_rng(seed)
    o = rng.uniform(-2.5, 2.5, (n, 3)).astype(np.float32)
    d = rng.normal(size=(n, 3))
    d = (d / np.linalg.norm(d, axis=1, keepdims=True)).astype(np.float32)
    return o, d


@pytest.mark.parametrize("K", (1, 4, 8, 16))
def test_same_hits_as_prt(ceiling, K):
    v, f, c = ceiling
    o, d = _rays()
    rs = RayScene(v, f, path="packet", threads=1)
    blocked = int(rs.occluded(o, d).sum())
    hits = int((rs.intersect(o, d).prim >= 0).sum())
    assert 0 < blocked < len(o) and 0 < hits < len(o)  # both answers occur
    assert c.run(o, d, False, K)[2] == blocked
    assert c.run(o, d, True, K)[2] == hits


def test_partial_packet_and_flags(ceiling):
    """A ray count that fills no packet evenly (the tail lanes are inactive), and the
    scene flags given are taken: without ROBUST these random rays (none passes exactly
    through an edge) give the same answer."""
    v, f, c = ceiling
    o, d = _rays(1237, seed=5)
    want = int(RayScene(v, f, path="packet", threads=1).occluded(o, d).sum())
    assert c.run(o, d, False, 8)[2] == want
    assert c.run(o, d, False, 8, flags=embree.SCENE_FLAGS & ~4)[2] == want
    seconds, cpu, _ = c.run(o, d, False, 8)
    assert seconds > 0 and cpu > 0
