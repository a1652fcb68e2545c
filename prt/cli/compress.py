"""``prt compress``: a transfer file in, its CPCA-compressed transfer file out.

Loads the transfer (:mod:`prt.io.transferfile`), fits clustered PCA to it
(:func:`prt.compress.transfer.compress_data`, a progress bar per fit) and writes the
compressed kind's file atomically; prints the compression ratio and the relative
reconstruction error. ``prt render``, ``prt relight`` and ``--vertex-radiance`` read the
result like any transfer file (the kind registry, :mod:`prt.kinds.cpca`).
"""

from __future__ import annotations

import argparse

from prt.cli import cpca
from prt.cli.options import Subparsers, add_command, check_output

#: ``prt compress --help``: the help line, the description and the examples.
USAGE = """compress a transfer file by clustered PCA

Compress a transfer file by clustered principal component analysis (Sloan et al. 2003):
vertices are grouped into K clusters, each keeping its mean and N principal components,
each vertex its cluster and N weights; frames are shaded from the compressed form
directly. The same as [transfer] compress = { clusters = K, components = N } in a scene.
--error E instead of --components N (scene: { clusters = K, error = E }) gives each
cluster the fewest components that keep its relative RMS error at most E.

examples:
  prt compress out/bunny.npz -o out/bunny_cpca.npz --clusters 64 --components 8
  prt compress out/bunny_glossy.npz -o out/bunny_glossy_cpca.npz --clusters 128 \\
      --components 8 --float16 --float16-basis --share-channels
  prt compress out/bunny.npz -o out/bunny_cpca.npz --clusters 64 --error 0.005
"""


def register(subparsers: Subparsers) -> argparse.ArgumentParser:
    p = add_command(subparsers, "compress", USAGE)
    p.add_argument("transfer", help="transfer file to compress (.npz, from prt precompute)")
    p.add_argument("-o", "--output", required=True, help="compressed transfer file (.npz)")
    p.add_argument("--clusters", type=int, required=True, metavar="K",
                   help="clusters (1 .. the vertices)")
    rate = p.add_mutually_exclusive_group(required=True)
    rate.add_argument("--components", type=int, metavar="N",
                      help="principal components per cluster (0 .. the floats per vertex: "
                           "C = order**2 for shadowed transfer, 3C interreflected, C*C or "
                           "3*C*C for glossy matrices)")
    rate.add_argument("--error", type=float, metavar="E",
                      help="instead of --components, variable rate: each cluster keeps the "
                           "fewest components whose relative RMS reconstruction error "
                           "(sqrt of its squared error over its rows' squared norm) is at "
                           "most E, in (0, 1)")
    p.add_argument("--seed", type=int, default=0, help="seed of the initial clusters")
    p.add_argument("--max-iterations", type=int, default=100, metavar="I",
                   help="at most I refit/assign rounds per fit (default 100; the fit stops "
                        "earlier once its error stops falling): a cap for large glossy "
                        "files, trading some error for time")
    p.add_argument("--float16", action="store_true",
                   help="store the per-vertex weights as float16")
    p.add_argument("--float16-basis", action="store_true",
                   help="store the cluster means and components as float16 too")
    p.add_argument("--share-channels", action="store_true",
                   help="per-channel glossy matrices (interreflected glossy): one mean and "
                        "basis per cluster for all three channels, each channel's matrix "
                        "its own row (a third of the bases' memory)")
    p.add_argument("--metric", choices=("radiance", "transfer"), default="radiance",
                   help="the error the fit minimises: radiance (default), the shaded "
                        "radiance's, which weights a glossy matrix's outputs by the "
                        "material's BRDF per SH band (vector transfer: the same as "
                        "transfer); transfer, the plain squared error of the rows")
    p.set_defaults(func=run)
    return p


def run(args: argparse.Namespace) -> int:
    from prt.io import transferfile

    out = check_output(args.output, (".npz",))
    data = transferfile.load(args.transfer)
    quiet = getattr(args, "quiet", False)
    compressed = cpca.compress(data, args.clusters, args.components, args.seed,
                               args.float16, quiet, args.error,
                               basis="float16" if args.float16_basis else "float32",
                               share_channels=args.share_channels,
                               max_iterations=args.max_iterations, metric=args.metric)
    transferfile.save(out, compressed)
    if not quiet:
        print(f"prt compress: {cpca.summary(data, compressed)} -> {out}")
    return 0
