"""Adaptive refinement: transfer where the light changes, not only where the mesh has
vertices.

Per-vertex transfer interpolated across a triangle is only as good as the triangle is
small compared with how fast the transfer changes on it (a contact shadow on a coarse
floor becomes a sawtooth). :func:`refine` runs the per-vertex engine
(:func:`prt.transfer.compute.compute`) once, then repeats rounds:

1. **measure** every edge: the distance between its two vertices' feature vectors,
   :meth:`prt.kinds.base.TransferKind.features` of the kind the mode produces. For the
   vector kinds that is |T_a - T_b| (all coefficients, all channels) divided by the
   largest DC term over the mesh: the largest change of outgoing radiance across the
   edge over every lighting of the SH norm of a uniform sky, as a fraction of the
   brightest vertex's radiance under that sky. It depends on no one lighting (a light
   along T_a - T_b attains it), is dimensionless, and is not divided by each vertex's own
   DC term, which would spend the budget on the Monte Carlo noise of dark corners that
   no image shows. A new kind plugs in by overriding ``features`` (a matrix kind:
   its flattened matrix over its DC-to-DC entry); nothing here looks at array shapes.
2. **choose** the geometric edges whose change exceeds the tolerance, largest first,
   at most :data:`ROUND_GROWTH` of the mesh's vertices per round and never past the
   budget; every index copy of a chosen edge (both sides of a crease, both layers of a
   double-sided surface) is split (:func:`prt.geometry.refine.split_edges`).
3. **compute only the new vertices**: ``compute(refined, settings, start=V, known=T)``
   traces the whole refined mesh (it occludes and reflects) but estimates only the new
   vertices; the old vertices' transfer is kept bit for bit.

It stops when no edge exceeds the tolerance, the vertex budget is spent, or after
:data:`MAX_ROUNDS`. Every round is checkpointed (the refined mesh and its transfer,
``rounds/round_NNN.npz`` in the checkpoint folder, atomically, beside the engine's
own chunk checkpoints of the round in progress): an interrupted run resumes from its
last finished round and gives the same bytes as an uninterrupted one. Everything is
deterministic for a seed, whatever the executor.
"""

from __future__ import annotations

import json
import logging
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from prt import atomic
from prt.errors import ParamError
from prt.geometry import refine as surgery
from prt.geometry.twins import TwinLayer
from prt.geometry.world import SceneMesh
from prt.kinds import registry
from prt.settings import TransferSettings
from prt.transfer.compute import TransferResult, compute
from prt.transfer.executor import Executor
from prt.transfer.plan import mesh_arrays
from prt.types import PathLike

log = logging.getLogger("prt")

#: Most new vertices of one round, as a fraction of the mesh's vertices: a round's
#: choice is made from the previous round's transfer, so smaller steps put vertices
#: where the refined transfer still changes (a shadow edge is found again at every
#: level) at the cost of more rounds, each rebuilding the ray-tracing scene of the
#: whole mesh. A quarter reaches 4x the vertices in about seven rounds.
ROUND_GROWTH = 0.25

#: Upper limit on rounds (each at least halves the chosen edges).
MAX_ROUNDS = 64

#: Version of the round checkpoints (a change of the measure or the choice bumps it).
REFINE_VERSION = 1


@dataclass
class Refined:
    """Output of :func:`refine`.

    Attributes
    ----------
    mesh : prt.geometry.world.SceneMesh, the refined mesh (the input's vertices first,
        unchanged, then the new ones)
    result : prt.transfer.compute.TransferResult, the transfer of every vertex of
        ``mesh`` (rays and seconds summed over the rounds this call ran)
    vertices_before : int
    rounds : int, refinement rounds (0: the mesh as given)
    largest_change : float, the largest remaining edge change (the measure above)
    tolerance : float or None, the edge tolerance (None without refinement)
    """

    mesh: SceneMesh
    result: TransferResult
    vertices_before: int
    rounds: int
    largest_change: float
    tolerance: float | None

    @property
    def vertices_after(self) -> int:
        return int(self.mesh.positions.shape[0])

    def summary(self) -> str:
        """One line: vertices before and after, rounds, largest remaining edge change."""
        if self.tolerance is None:
            return f"{self.vertices_after} vertices (no refinement)"
        return (f"refined {self.vertices_before} -> {self.vertices_after} vertices in "
                f"{self.rounds} rounds, largest remaining edge change "
                f"{self.largest_change:.3g} (tolerance {self.tolerance:g})")


def edge_changes(mesh: SceneMesh, coeffs: Any, kind: str
                 ) -> tuple[NDArray[np.int64], NDArray[np.int64], NDArray[np.int64],
                            NDArray[np.float64], NDArray[np.int64]]:
    """The change of transfer across every edge.

    Returns
    -------
    edges, face_edge, geo : as :func:`prt.geometry.refine.mesh_edges`
    change : (G,) float64, per geometric edge, the largest over its index copies of
        |f_a - f_b| with f = ``kind.features(coeffs)``
    cost : (G,) int64, the new vertices splitting it costs (its index copies)
    """
    edges, face_edge, geo = surgery.mesh_edges(mesh.positions, mesh.faces)
    X = registry.get(kind).features(coeffs)
    d = np.linalg.norm(X[edges[:, 0]] - X[edges[:, 1]], axis=1)
    G = int(geo.max()) + 1
    change = np.zeros(G)
    np.maximum.at(change, geo, d)
    cost = np.bincount(geo, minlength=G)
    return edges, face_edge, geo, change, cost


def choose(change: np.ndarray, cost: np.ndarray, tolerance: float, budget: int) -> NDArray[np.bool_]:
    """(G,) bool: the geometric edges to split, largest change first, over
    ``tolerance``, their costs summing to at most ``budget`` (a strict prefix of that
    order, ties by edge id: deterministic).

    Largest change first, not change times length: on the bunny at 4x the vertices the
    length-weighted order measured the same image error (0.0059 against 0.0056, standard
    error 0.001, ``tools/refine_error.py``)."""
    over = np.flatnonzero(change > tolerance)
    order = over[np.lexsort((over, -change[over]))]
    n = int(np.searchsorted(np.cumsum(cost[order]), budget, side="right"))
    out = np.zeros(change.shape[0], bool)
    out[order[:n]] = True
    return out


def kind_of(settings: TransferSettings, mesh: SceneMesh) -> str:
    """The transfer kind a precompute of ``mesh`` produces: the mode's, or its glossy
    kind when the mesh has glossy vertices (:mod:`prt.kinds.glossy`)."""
    if not np.any(getattr(mesh, "glossy", False)):
        return settings.kind
    return "glossy_channel" if settings.mode == "interreflected" else "glossy"


def check_refinable(settings: TransferSettings, mesh: SceneMesh) -> None:
    """PrtError unless ``settings.refine`` can refine ``mesh``: the vertex budget must
    exceed the mesh's vertex count (ParamError ``refine``)."""
    ref = settings.refine
    if ref is None:
        return
    V = int(np.shape(mesh.positions)[0])
    if ref.max_vertices <= V:
        raise ParamError("refine", f"max_vertices {ref.max_vertices} must exceed the mesh's "
                         f"{V} vertices")


def refine(mesh: SceneMesh, settings: TransferSettings, *, executor: Executor | None = None,
           threads: int | None = None, checkpoint: PathLike | None = None, resume: bool = False,
           progress: Callable[[int], object] | None = None, chunk_rays: int | None = None,
           on_round: Callable[[int, int, int], object] | None = None,
           finish: Callable[[SceneMesh, TransferResult], object] | None = None) -> Refined:
    """Transfer of ``mesh`` refined where it changes most (``settings.refine``).

    Parameters
    ----------
    mesh : prt.geometry.world.SceneMesh, world space, with its twin layer
    settings : prt.settings.TransferSettings; without ``refine`` this is one
        :func:`prt.transfer.compute.compute`
    executor, threads, progress, chunk_rays : passed to every ``compute``
    checkpoint : path, optional: the folder of the round checkpoints (and of each
        round's chunk checkpoints); removed on success
    resume : bool, continue from the last finished round (and its chunks) of an
        interrupted identical job
    on_round : callable(round, vertices_before, vertices_after), optional, called after
        each round
    finish : callable(mesh, TransferResult), optional, writes the result durably (e.g.
        the transfer file); the checkpoints are removed only after it returns

    Returns
    -------
    Refined

    Raises
    ------
    ParamError, PrtError
        From :func:`check_refinable`.
    """
    ref = settings.refine
    V0 = int(np.shape(mesh.positions)[0])
    run: dict[str, Any] = {"executor": executor, "threads": threads, "progress": progress,
                           "chunk_rays": chunk_rays, "resume": resume}
    folder = None if checkpoint is None else Path(checkpoint)
    t0 = time.perf_counter()
    if ref is None:
        res = compute(mesh, settings, checkpoint=folder, **run,
                      finish=None if finish is None else lambda r: finish(mesh, r))
        return Refined(mesh, res, V0, 0, 0.0, None)
    check_refinable(settings, mesh)
    key = _key(mesh, settings, chunk_rays)
    rounds = None if folder is None else folder / "rounds"
    kind = kind_of(settings, mesh)
    state = _load_last(rounds, key, mesh, kind) if resume and rounds is not None else None
    rays = 0
    if state is None:
        # each round is saved (finish) before its chunk checkpoints are removed
        res = compute(mesh, settings, checkpoint=_sub(folder, 0), **run,
                      finish=lambda r: _save(rounds, 0, key, mesh, r.coeffs, r.bounces,
                                             kind))
        k, coeffs, bounces, rays = 0, res.coeffs, res.bounces, res.rays
    else:
        k, mesh, coeffs, bounces = state
        log.info("resuming refinement after round %d (%d vertices)", k,
                 mesh.positions.shape[0])
    while True:
        _, _, geo, change, cost = edge_changes(mesh, coeffs, kind)
        V = mesh.positions.shape[0]
        budget = min(ref.max_vertices - V, max(1, int(ROUND_GROWTH * V)))
        pick = choose(change, cost, ref.tolerance, budget)
        if k >= MAX_ROUNDS or not pick.any():
            break
        refined, _ = surgery.split_edges(mesh, pick[geo])
        grown: dict[str, Any] = {}

        def keep(sub, k=k, refined=refined, coeffs=coeffs, bounces=bounces, grown=grown):
            grown["coeffs"] = registry.get(kind).concat(coeffs, sub.coeffs)
            grown["bounces"] = max(bounces, sub.bounces)
            _save(rounds, k + 1, key, refined, grown["coeffs"], grown["bounces"], kind)

        sub = compute(refined, settings, checkpoint=_sub(folder, k + 1), start=V,
                      known=coeffs, finish=keep, **run)
        coeffs, bounces = grown["coeffs"], grown["bounces"]
        mesh, k, rays = refined, k + 1, rays + sub.rays
        if on_round is not None:
            on_round(k, V, mesh.positions.shape[0])
    res = TransferResult(coeffs, settings, bounces, rays, time.perf_counter() - t0)
    if finish is not None:
        finish(mesh, res)
    if rounds is not None:
        _clear(folder, rounds)
    largest = float(change.max(initial=0.0))
    return Refined(mesh, res, V0, k, largest, ref.tolerance)


# ---------------------------------------------------------------- round checkpoints


def _key(mesh, settings, chunk_rays):
    st = settings
    return {"version": REFINE_VERSION, "mesh": mesh_arrays(mesh).hash(), "order": st.order,
            "mode": st.mode, "samples": st.samples, "bounces": st.bounces,
            "tolerance": st.tolerance, "seed": st.seed, "chunk_rays": chunk_rays,
            "max_vertices": st.refine.max_vertices, "refine_tolerance": st.refine.tolerance,
            "growth": ROUND_GROWTH}


def _sub(folder, k):
    return None if folder is None else folder / f"round_{k:03d}"


def _save(rounds, k, key, mesh, coeffs, bounces, kind):
    """Round k's mesh and transfer, atomically (the kind's own file members)."""
    if rounds is None:
        return
    rounds.mkdir(parents=True, exist_ok=True)
    members = {f"t_{n}": a for n, a in registry.get(kind).to_members(coeffs).items()}
    with atomic.atomic_path(rounds / f"round_{k:03d}.npz") as tmp:
        atomic.save_npz(tmp, dict(
            key=np.array(json.dumps(key, sort_keys=True)), round=k, bounces=bounces,
            positions=mesh.positions, normals=mesh.normals, faces=mesh.faces,
            albedo=mesh.albedo, object_id=mesh.object_id, double_sided=mesh.double_sided,
            face_twin=mesh.twins.face_twin, n_traced=mesh.twins.n_traced,
            glossy=mesh.glossy, specular=mesh.specular, exponent=mesh.exponent, **members))
    for old in rounds.glob("round_*.npz"):  # only the last round is needed to resume
        if old.name != f"round_{k:03d}.npz":
            old.unlink()


def _load_last(rounds, key, mesh, kind):
    """(round, mesh, coeffs, bounces) of the last finished round of this job, or None."""
    want = json.dumps(key, sort_keys=True)
    for f in sorted(rounds.glob("round_*.npz"), reverse=True):
        try:
            with np.load(f, allow_pickle=False) as z:
                if str(z["key"]) != want:
                    log.warning("refinement checkpoint %s is for another job; starting "
                                "over", f)
                    return None
                def read(n: str, z: Any = z) -> Any:
                    return z[f"t_{n}"]

                coeffs = registry.get(kind).from_members(read)
                refined = SceneMesh(
                    positions=z["positions"], normals=z["normals"], faces=z["faces"],
                    albedo=z["albedo"], object_id=z["object_id"],
                    double_sided=z["double_sided"], names=list(mesh.names),
                    reports=list(mesh.reports),
                    twins=TwinLayer(z["face_twin"], int(z["n_traced"])), glossy=z["glossy"],
                    specular=z["specular"], exponent=z["exponent"])
                return int(z["round"]), refined, coeffs, int(z["bounces"])
        except Exception:  # a damaged checkpoint is recomputed, never trusted
            log.warning("refinement checkpoint %s is damaged; ignoring it", f)
    return None


def _clear(folder, rounds):
    for f in rounds.glob("round_*.npz"):
        f.unlink()
    for d in (rounds, folder):
        try:
            d.rmdir()
        except OSError:  # not empty (something else lives there) or already gone
            pass
