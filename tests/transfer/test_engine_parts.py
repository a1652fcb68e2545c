"""The precompute engine's parts (prt.transfer.plan, .estimators, .executor, .store) are
replaceable: the plan and the estimators are plain picklable values and functions, any
Executor gives the same bytes, and the store keys chunks by the job."""

import multiprocessing
import pickle
from concurrent.futures import ProcessPoolExecutor

import numpy as np
import pytest
import trimesh

from prt.errors import ParamError
from prt.geometry.mesh import ground_plane
from prt.geometry.normals import vertex_normals
from prt.geometry.world import SceneMesh
from prt.settings import TransferSettings
from prt.transfer import estimators
from prt.transfer.compute import compute
from prt.transfer.executor import Executor, ThreadExecutor
from prt.transfer.plan import Plan, chunk_vertices, mesh_arrays
from prt.transfer.store import ChunkStore


@pytest.fixture(scope="module")
def mesh():
    s = trimesh.creation.icosphere(2)
    gv, gf = ground_plane([0, 0, 0], [4, 4], 6)
    v = np.concatenate([s.vertices + [0, 1, 0], gv])
    f = np.concatenate([s.faces, gf + len(s.vertices)])
    n = np.concatenate([vertex_normals(s.vertices, s.faces), vertex_normals(gv, gf)])
    V, F = len(v), len(f)
    return SceneMesh(v, n, f, np.full((V, 3), 0.6, np.float32), np.zeros(V, np.int32),
                     np.zeros(F, bool))


class ReversedSerial(Executor):
    """Every task in this thread, last first: completion order must not matter."""

    def run(self, fn, shared, tasks):
        for i in reversed(range(len(tasks))):
            yield i, fn(*shared, *tasks[i])


class Processes(Executor):
    """Tasks in other processes (spawned: nothing inherited), as a cluster would run them."""

    def run(self, fn, shared, tasks):
        ctx = multiprocessing.get_context("spawn")
        with ProcessPoolExecutor(2, mp_context=ctx) as pool:
            futures = [pool.submit(fn, *shared, *t) for t in tasks]
            for i, fut in enumerate(futures):
                yield i, fut.result()


@pytest.mark.parametrize("mode", ["shadowed", "interreflected"])
def test_any_executor_gives_the_same_bytes(mesh, mode):
    st = TransferSettings(order=3, mode=mode, samples=32, seed=5)
    ref = compute(mesh, st, executor=ThreadExecutor(2), chunk_rays=32 * 100).coeffs
    other = compute(mesh, st, executor=ReversedSerial(), chunk_rays=32 * 100).coeffs
    assert ref.tobytes() == other.tobytes()
    with pytest.raises(ParamError, match="threads and executor exclude each other"):
        compute(mesh, st, executor=ReversedSerial(), threads=2)


def test_estimators_run_in_other_processes(mesh):
    st = TransferSettings(order=3, mode="interreflected", samples=16, bounces=2, seed=1)
    ref = compute(mesh, st, threads=1, chunk_rays=16 * 200)
    far = compute(mesh, st, executor=Processes(), chunk_rays=16 * 200)
    assert far.coeffs.tobytes() == ref.coeffs.tobytes() and far.rays == ref.rays


def test_plan_and_estimators_are_plain_values(mesh):
    st = TransferSettings(order=2, mode="interreflected", samples=8, seed=3)
    plan = Plan.make(mesh_arrays(mesh), st, chunk_rays=8 * 50)
    back = pickle.loads(pickle.dumps((plan.geometry, st, estimators.interreflected_chunk)))
    assert back[2] is estimators.interreflected_chunk and back[1] == st
    lo, hi = plan.bounds[1]
    a = estimators.interreflected_chunk(back[0], st, lo, hi)
    b = estimators.interreflected_chunk(plan.geometry, st, lo, hi)
    assert set(a) == set(estimators.RESULT_KEYS["interreflected"])
    for k in a:
        assert a[k].tobytes() == b[k].tobytes(), k
    assert a["T"].shape == (hi - lo, 4) and a["indptr"].shape == (hi - lo + 1,)
    # the chunks tile the vertices in order; their size depends on the job only
    assert plan.bounds[0][0] == 0 and plan.bounds[-1][1] == len(mesh.positions)
    assert all(x[1] == y[0] for x, y in zip(plan.bounds, plan.bounds[1:], strict=False))
    assert chunk_vertices(10**6, 256) == chunk_vertices(10**6, 256, None) == 512


def test_the_job_key_changes_with_what_changes_the_chunks(mesh):
    arrays = mesh_arrays(mesh)
    st = TransferSettings(order=2, mode="shadowed", samples=8, seed=3)
    key = Plan.make(arrays, st).key
    assert Plan.make(arrays, st).key == key
    for other in (st.override(seed=4), st.override(samples=16), st.override(order=3),
                  st.override(mode="interreflected")):
        assert Plan.make(arrays, other).key != key
    # bounces are applied after the chunks: a stored chunk serves every bounce setting
    ir = st.override(mode="interreflected")
    assert Plan.make(arrays, ir.override(bounces=1)).key == Plan.make(arrays, ir).key
    moved = SceneMesh(mesh.positions + 1e-9, mesh.normals, mesh.faces, mesh.albedo,
                      mesh.object_id, mesh.double_sided)
    assert Plan.make(mesh_arrays(moved), st).key["mesh"] != key["mesh"]


def test_store_keeps_one_job_and_distrusts_damage(tmp_path):
    folder = tmp_path / "ck"
    s = ChunkStore(folder, {"job": 1}, resume=False)
    s.save(0, 0, 2, {"T": np.ones((2, 4))})
    s.save(1, 2, 4, {"T": np.zeros((2, 4))})
    (folder / "chunk_000001.npz").write_bytes(b"garbage")
    again = ChunkStore(folder, {"job": 1}, resume=True)
    load = {0: lambda st: st.load(0, 0, 2, ("T",), 4, 4),
            1: lambda st: st.load(1, 2, 4, ("T",), 4, 4)}
    np.testing.assert_array_equal(load[0](again)["T"], np.ones((2, 4)))
    assert load[1](again) is None and again.load(7, 14, 16, ("T",), 16, 4) is None
    assert again.load(0, 0, 2, ("T",), 4, 9) is None  # not this job's shape
    other = ChunkStore(folder, {"job": 2}, resume=True)  # another job: starts over
    assert load[0](other) is None
    other.clear()
    assert not folder.exists()
