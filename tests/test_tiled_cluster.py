"""The local Dask cluster of the tiled path (`tiled.cluster.dask_client`): what its worker
processes run with."""

from __future__ import annotations

import pytest

pytest.importorskip("distributed", reason="the tiled path is the optional [tiled] extra")


def test_the_local_cluster_keeps_dasks_housekeeping_rare():
    """Issue 32, case 9: Dask's profiler, tick and monitors took about a tenth of a core
    on an idle 2-worker cluster; the local cluster's workers run with `QUIET_DASK`."""
    from skyroute.tiled.cluster import QUIET_DASK, dask_client

    def config():
        import dask

        return {k: dask.config.get(k) for k in QUIET_DASK}

    with dask_client(1) as client:
        seen = list(client.run(config).values())
    assert seen and all(c == QUIET_DASK for c in seen)


def test_the_workers_keep_glibcs_sliding_mmap_threshold():
    """Dask's nanny sets MALLOC_TRIM_THRESHOLD_ in its workers, which switches glibc's
    sliding mmap threshold off: every large array of a tile page-faults in anew (11 % of a
    tile's CPU, `WORKER_MALLOC`). The local cluster's workers run without it."""
    from skyroute.tiled.cluster import dask_client

    def environ():
        import os

        return os.environ.get("MALLOC_TRIM_THRESHOLD_"), os.environ.get("OMP_NUM_THREADS")

    with dask_client(1) as client:
        seen = list(client.run(environ).values())
    assert seen == [(None, "1")]  # Dask's other settings for its workers stay
