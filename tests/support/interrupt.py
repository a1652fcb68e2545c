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


def ctrl_c_able():
    """``preexec_fn`` for a :class:`subprocess.Popen` that a test will send SIGINT: the
    child gets SIGINT's default action back. A shell without job control starts
    background commands with SIGINT ignored (POSIX), the child inherits that, and Python
    then installs no KeyboardInterrupt handler: a suite run as ``make test &`` would see
    the child ignore the test's Ctrl-C."""
    import signal

    signal.signal(signal.SIGINT, signal.SIG_DFL)
