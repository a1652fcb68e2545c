"""CPCA compression as ``prt compress`` and ``prt precompute`` (a scene's
``[transfer] compress``) run it: a progress bar over the fit's iterations and the
summary line (:mod:`prt.compress.transfer`)."""

from __future__ import annotations

from typing import TYPE_CHECKING

if TYPE_CHECKING:  # for the annotations only: the command imports lazily
    from prt.io.transferfile import TransferData


def compress(data: TransferData, clusters: int, components: int | None, seed: int,
             float16: bool, quiet: bool, error: float | None = None, basis: str = "float32",
             share_channels: bool = False, max_iterations: int = 100,
             metric: str = "radiance") -> TransferData:
    """``data`` (:class:`prt.io.transferfile.TransferData`) with its transfer compressed
    (N ``components`` per cluster, or variable rate to the relative RMS ``error``), a
    tqdm bar showing the iterations and the squared error; ``basis``,
    ``share_channels``, ``max_iterations`` and ``metric`` as
    :func:`prt.compress.transfer.compress`."""
    from tqdm import tqdm

    from prt.compress.transfer import check, compress_data

    # impossible K or N, or a compressed transfer: said before the bar starts
    check(data.kind, data.positions.shape[0], data.order ** 2, clusters, components, error,
          max_iterations)
    bar = tqdm(unit=" it", desc="CPCA", disable=quiet, dynamic_ncols=True)

    def progress(iteration, error):
        bar.set_postfix_str(f"squared error {error:.4g}", refresh=False)
        bar.update(1)

    try:
        return compress_data(data, clusters, components, seed=seed,
                             weights="float16" if float16 else "float32", progress=progress,
                             error=error, basis=basis, share_channels=share_channels,
                             max_iterations=max_iterations, metric=metric)
    finally:
        bar.close()


def summary(data: TransferData, compressed: TransferData) -> str:
    """The summary line: sizes, ratio and relative errors of ``compressed`` (a
    TransferData) against ``data``."""
    from prt.compress.transfer import summary

    return summary(int(data.coeffs.nbytes), compressed.coeffs)
