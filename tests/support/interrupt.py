"""Interrupting a precompute as Ctrl-C would, from its progress callback."""


def interrupt_after(n):
    """A ``progress`` callback for :func:`prt.transfer.compute.compute` that raises
    KeyboardInterrupt on its n-th call, i.e. once n chunks are done (and, with a
    checkpoint, saved)."""
    calls = []

    def progress(rays):
        calls.append(rays)
        if len(calls) == n:
            raise KeyboardInterrupt

    return progress
