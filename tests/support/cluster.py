"""Dask clusters for the distributed tests: on 127.0.0.1 only, no dashboard, closed
by the fixture that starts them, their worker processes children of the test process
(they die with it), and every wait bounded."""

import contextlib
import os
import signal
import time

import pytest


@contextlib.contextmanager
def local_cluster(n_workers=2, **kw):
    """A LocalCluster of ``n_workers`` single-threaded worker processes (nannies)."""
    distributed = pytest.importorskip("distributed")
    cluster = distributed.LocalCluster(
        n_workers=n_workers, threads_per_worker=1, processes=True, host="127.0.0.1",
        dashboard_address="127.0.0.1:0", silence_logs=50, **kw)
    try:
        yield cluster
    finally:
        cluster.close(timeout=20)


def worker_pids(client):
    """{worker address: pid} of the cluster's workers."""
    return client.run(os.getpid)


def kill_worker(pid):
    """SIGKILL a worker process, as the OOM killer or a crash would."""
    os.kill(pid, signal.SIGKILL)


def wait_for(predicate, timeout=20.0, what="condition"):
    """Poll ``predicate`` every 20 ms for at most ``timeout`` seconds."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if predicate():
            return
        time.sleep(0.02)
    raise AssertionError(f"timed out after {timeout} s waiting for {what}")
