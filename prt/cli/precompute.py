"""``prt precompute``: a scene file in, a transfer file out.

Loads the scene (:mod:`prt.io.scene`), builds the welded world mesh, computes the transfer
(:func:`prt.transfer.compute.compute`) with a progress bar (ETA, rays/s) and writes the versioned
``.npz`` (:mod:`prt.io.transferfile`). Chunks are checkpointed in ``OUT.partial/``; after a
Ctrl-C or a kill, ``--resume`` continues without recomputing finished chunks and writes
the same bytes an uninterrupted run would. The output is locked (``OUT.lock``,
:mod:`prt.lock`) for the whole job, so two runs never share a checkpoint; the chunks are
removed only once the output is durably written; the memory the job needs is checked
against the machine's before anything is allocated (:mod:`prt.transfer.footprint`).
``--cluster`` (or ``[transfer] cluster``) runs the chunks on a Dask cluster
(:mod:`prt.transfer.distributed`, docs/DISTRIBUTED.md) to the same result; ``--threads``
runs locally even when the scene names a cluster. ``[transfer] compress = { clusters = K,
components = N }`` writes the transfer CPCA-compressed (:mod:`prt.compress`; ``--float16``
then stores the weights as float16).
"""

from __future__ import annotations

import argparse
import contextlib
import logging
from pathlib import Path

from prt import atomic, lock
from prt.cli import cpca
from prt.cli.options import Subparsers, add_command, check_output
from prt.compress.transfer import check as check_compression
from prt.errors import ParamError, PrtError, interrupted
from prt.io import scene as scenemod
from prt.io import transferfile
from prt.settings import (
    DEFAULT_REFINE_TOLERANCE,
    MODES,
    VERTEX_TRANSFERS,
    Refinement,
    check_cluster,
)
from prt.transfer import footprint
from prt.transfer.distributed import WorkersLost
from prt.transfer.executor import ThreadExecutor
from prt.transfer.refine import check_refinable, kind_of, refine
from prt.transfer.store import discard_if_empty
from prt.types import PathLike

log = logging.getLogger("prt")


#: ``prt precompute --help``: the help line, the description and the examples.
USAGE = """compute per-vertex SH transfer of a scene

Compute the per-vertex spherical-harmonics transfer of a TOML scene (unshadowed,
shadowed or interreflected) and write it to a .npz file. Options given here override the
scene's [transfer] table.

examples:
  prt precompute scenes/bunny.toml -o out/bunny.npz
  prt precompute scenes/cornell.toml -o out/cornell.npz --refine 40000
  prt precompute scenes/cornell.toml -o out/cornell.npz --samples 512 --bounces 3
  prt precompute scenes/bunny.toml -o out/bunny.npz --resume
  prt precompute scenes/bunny.toml -o out/bunny.npz --cluster local:2
  prt precompute scenes/bunny.toml -o out/bunny.npz --cluster tcp://10.0.0.5:8786
"""


def register(subparsers: Subparsers) -> argparse.ArgumentParser:
    p = add_command(subparsers, "precompute", USAGE)
    p.add_argument("scene", help="scene file (.toml)")
    p.add_argument("-o", "--output", required=True, help="transfer file to write (.npz)")
    p.add_argument("--order", type=int, help="SH order n (n*n coefficients); scene default")
    p.add_argument("--mode", choices=MODES, help="transfer mode; scene default")
    p.add_argument("--samples", type=int, help="rays per vertex; scene default")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--bounces", type=int, help="interreflection bounces; scene default")
    g.add_argument("--tolerance", type=float,
                   help="bounce until a bounce adds less than this fraction")
    p.add_argument("--seed", type=int, help="sampling seed; scene default")
    p.add_argument("--vertex-transfer", choices=VERTEX_TRANSFERS,
                   help="what a vertex's transfer is: point (the vertex point itself, the "
                        "default) or face_limit (the surface just inside its faces, as a "
                        "per-pixel renderer sees it); scene default")
    p.add_argument("--refine", metavar="N[,t]",
                   help="refine the mesh where the transfer changes most, to at most N "
                        "vertices, until no edge changes by more than t (default "
                        f"{DEFAULT_REFINE_TOLERANCE:g}); scene default")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--threads", type=int, help="worker threads; all CPUs when omitted")
    g.add_argument("--cluster", metavar="SPEC",
                   help="run on Dask: local:N worker processes, or tcp://HOST:PORT of a "
                        "scheduler (docs/DISTRIBUTED.md); scene default")
    p.add_argument("--float16", action="store_true", help="store coefficients as float16")
    p.add_argument("--resume", action="store_true",
                   help="continue an interrupted run from its checkpoint (OUT.partial/)")
    p.set_defaults(func=run)
    return p


def checkpoint_folder(output: PathLike) -> Path:
    """Where per-chunk checkpoints of ``output`` live: ``OUT.partial/`` beside it."""
    out = Path(output)
    return out.with_name(out.name + ".partial")


def run(args: argparse.Namespace) -> int:
    out = check_output(args.output, (".npz",))
    sc = scenemod.load(args.scene)
    # the flags override the scene's [transfer] table (a flag's ParamError names the flag)
    st = sc.transfer.override(order=args.order, mode=args.mode, samples=args.samples,
                              bounces=args.bounces, tolerance=args.tolerance, seed=args.seed,
                              vertex_transfer=args.vertex_transfer,
                              refine=None if args.refine is None else
                              Refinement.of(args.refine))
    # the flags override the scene's cluster too; --threads runs here whatever it says
    cluster = None if args.threads is not None else (args.cluster or sc.cluster)
    if st.mode == "unshadowed":  # a closed form: no rays, nothing to distribute
        cluster = None
    if cluster is not None:
        check_cluster(cluster)
    ckpt = checkpoint_folder(out)
    with atomic.new_folders(out.parent), lock.locked(out, "prt precompute"):
        atomic.remove_temporaries(out)  # of a final write a kill interrupted
        try:
            # connect first: an unreachable scheduler or a refused worker fails before
            # the mesh is built
            with _executor(cluster, args.threads) as executor:
                return _precompute(args, sc, st, executor, cluster, out, ckpt)
        except WorkersLost as exc:  # one line: the message says --resume continues
            discard_if_empty(ckpt)
            raise PrtError(f"{exc} (checkpoint {ckpt})") from None
        except BaseException as exc:
            if discard_if_empty(ckpt):
                log.warning("finished chunks are kept in %s; %s", ckpt,
                            "run again with --resume to continue" if interrupted(exc)
                            else "--resume reuses them")
            raise


def _precompute(args, sc, st, executor, cluster, out, ckpt):
    from tqdm import tqdm

    mesh = sc.build()
    V = mesh.positions.shape[0]
    check_refinable(st, mesh)  # before any output: a budget below the mesh is a mistake
    if sc.compress is not None:  # as early: K and N must fit (refinement only adds vertices)
        try:
            check_compression(kind_of(st, mesh), V, st.order ** 2, sc.compress.clusters,
                              sc.compress.components, sc.compress.error)
        except ParamError as exc:
            raise PrtError(f"{sc.path}: [transfer] compress {exc}") from None
    Vmax = V if st.refine is None else max(V, st.refine.max_vertices)
    # a refined mesh has about two faces per vertex more, as a split of an edge makes
    # (on a cluster the chunks in flight are in the workers' memory, Dask's limit there)
    footprint.check_precompute(Vmax, mesh.faces.shape[0] + 2 * (Vmax - V), st,
                               executor.threads if cluster is None else 0,
                               int(mesh.glossy.sum()))
    log.info("%s: %d vertices, %d faces; %s", sc.path, V, mesh.faces.shape[0], st.describe())
    total = 0 if st.mode == "unshadowed" else V * st.samples
    quiet = getattr(args, "quiet", False)
    written = []  # the compression summary
    bar = tqdm(total=total, unit=" rays", unit_scale=True, dynamic_ncols=True,
               disable=quiet or total == 0, desc="precompute", smoothing=0.1)

    def grew(k, before, after):  # a refinement round: its new vertices' rays join the bar
        bar.total += (after - before) * (0 if st.mode == "unshadowed" else st.samples)
        bar.refresh()
        log.info("refinement round %d: %d -> %d vertices", k, before, after)

    def write(refined, res):  # before the checkpoint goes: a failed write keeps every chunk
        bar.close()
        # compressed: fitted to the float32 transfer, --float16 then stores the weights
        coeffs = res.coeffs.astype("float16") if args.float16 and not sc.compress else \
            res.coeffs
        data = transferfile.TransferData.from_result(refined, res, sc.hash, coeffs=coeffs)
        if sc.compress is not None:
            plain = data
            data = cpca.compress(data, sc.compress.clusters, sc.compress.components,
                                 st.seed, args.float16, quiet, sc.compress.error)
            written.append(cpca.summary(plain, data))
        transferfile.save(out, data)

    try:
        progress = bar.update if cluster is None else _cluster_progress(bar, executor)
        done = refine(mesh, st, executor=executor, checkpoint=ckpt, resume=args.resume,
                      progress=progress, on_round=grew, finish=write)
    finally:
        bar.close()
    res, V = done.result, done.vertices_after
    rate = res.rays / res.seconds if res.seconds > 0 else 0.0
    where = "" if cluster is None else (
        f" on {cluster}: {_count(len(executor.workers_seen), 'worker')} seen, "
        f"{_count(executor.retried, 'task')} retried")
    if not quiet:
        if st.refine is not None:
            print(f"prt precompute: {done.summary()}")
        for line in written:
            print(f"prt precompute: compressed {line}")
        print(f"prt precompute: {V} vertices, {res.rays} rays, {res.seconds:.2f} s, "
              f"{rate / 1e6:.2f} M rays/s{where} -> {out}")
    return 0


def _count(n, what):
    return f"{n} {what}{'s' * (n != 1)}"


def _executor(cluster, threads):
    """The executor of a run: a Dask cluster, or local threads."""
    if cluster is None:
        return contextlib.nullcontext(ThreadExecutor(threads))
    from prt.transfer.distributed import DaskExecutor

    return DaskExecutor(cluster)


def _cluster_progress(bar, executor):
    """Progress that also shows the cluster: workers seen and tasks retried."""
    def update(rays):
        bar.set_postfix_str(f"{len(executor.workers_seen)} workers, "
                            f"{executor.retried} retried", refresh=False)
        bar.update(rays)
    return update
