"""The Dask side of the tiled path: a local cluster (or an existing one), the plugin that
loads the networks once per worker, and the tasks the workers run. The tasks are plain
functions of numpy arrays (`perceive.tile_prediction`, `perceive.weight_tile`), so the same
code runs on this machine's cores or on a remote `distributed` cluster.
"""

from __future__ import annotations

import contextlib
import logging
from collections.abc import Iterator

import numpy as np

from skyroute.errors import SkyrouteError

PLUGIN = "skyroute-models"
#: Dask's housekeeping, made rare for the local cluster: its statistical profiler (a stack
#: sample of every thread each 10 ms), the event-loop health tick (20 ms), work stealing
#: (the client keeps two tiles in flight per worker itself) and the system and memory
#: monitors. Measured on a 2-worker cluster left idle for 20 s (CPU time of the process
#: tree, load average ~8): 0.10-0.12 CPU seconds per second with Dask's defaults, 0.013
#: with these: about a tenth of a core that the networks get back for the whole run.
QUIET_DASK = {
    "distributed.worker.profile.enabled": False,
    "distributed.admin.tick.interval": "1s",
    "distributed.scheduler.work-stealing": False,
    "distributed.admin.system-monitor.interval": "5s",
    "distributed.admin.system-monitor.gil.enabled": False,
    "distributed.worker.memory.monitor-interval": "2s",
}


def _models_plugin(mode: str):
    from distributed.diagnostics.plugin import WorkerPlugin

    class ModelsPlugin(WorkerPlugin):
        """Loads the networks of one perception mode once per worker, their runtime
        (ONNX Runtime or torch) and each task's moments kernel (numba) using as many
        threads as the worker runs tasks (the local cluster's workers run one each, so
        they share the cores without oversubscribing them)."""

        name = PLUGIN

        def __init__(self, mode: str) -> None:
            self.mode = mode
            self.models = None
            self.threads = 1

        def setup(self, worker) -> None:
            from skyroute.perception.predict import pick_runtime
            from skyroute.pipeline import load_models

            self.threads = max(1, int(getattr(worker.state, "nthreads", 1)))
            if pick_runtime() == "torch":
                import torch

                torch.set_num_threads(self.threads)
            self.models = load_models("none", amodal=self.mode == "amodal",
                                      threads=self.threads)

    return ModelsPlugin(mode)


def _worker_tile(pixels: np.ndarray, mode: str, samples: int, seed: int,
                 offset: tuple[int, int], resolution: float | None,
                 nadir: tuple[float, float] | None, overlap: int, margin: int) -> dict:
    """The task: one tile on a Dask worker, with the networks its plugin loaded, its maps
    weighted for the blend (`weight_tile`) so that the client only adds them."""
    import numba  # its thread count is per calling thread: this task's
    from distributed import get_worker

    plugin = get_worker().plugins[PLUGIN]
    numba.set_num_threads(min(plugin.threads, numba.config.NUMBA_NUM_THREADS))
    from skyroute.tiled.perceive import tile_prediction, weight_tile

    return weight_tile(tile_prediction(plugin.models, pixels, mode, samples, seed, offset,
                                      resolution, nadir), overlap, margin)


def _worker_ood(pixels: np.ndarray, seed: int, offset: tuple[int, int],
                resolution: float | None, nadir: tuple[float, float] | None):
    """The segmenter's out-of-domain score of one tile (one MC sample: the score reads
    only the trunk's features), as the in-memory visible pass scores the photo."""
    from distributed import get_worker

    from skyroute.pipeline import mask_pass

    seg = get_worker().plugins[PLUGIN].models.segmenter
    return mask_pass(seg, pixels, samples=1, seed=seed, resolution=resolution,
                     offset=offset, nadir=nadir).ood


def _worker_factor(mode: str, resolution: float | None) -> float:
    """The resampling factor of the main network of `mode` on a worker (its model card)."""
    from distributed import get_worker

    models = get_worker().plugins[PLUGIN].models
    return float((models.amodal if mode == "amodal" else models.segmenter)
                 .resample_factor(resolution))


@contextlib.contextmanager
def dask_client(workers: int | None = None, scheduler: str | None = None) -> Iterator:
    """A `distributed.Client`: on an existing cluster at `scheduler`, else on a new
    `LocalCluster` of `workers` single-threaded worker processes (default: all cores)."""
    try:
        from distributed import Client, LocalCluster
    except ImportError:
        raise SkyrouteError("tiled processing needs Dask: pip install 'skyroute[tiled]' "
                            "(dask[distributed])") from None
    import os

    if scheduler is not None:
        try:
            client = Client(scheduler, timeout="20s")
        except (OSError, TimeoutError, ValueError) as e:
            raise SkyrouteError(f"cannot reach the Dask scheduler at {scheduler}: "
                                f"{str(e).splitlines()[0] if str(e) else type(e).__name__}"
                                ) from None
        with client:
            try:
                client.wait_for_workers(1, timeout=60)
            except TimeoutError:
                raise SkyrouteError(f"the Dask cluster at {scheduler} has no workers (waited "
                                    "60 s); start some with `dask worker ADDRESS`") from None
            yield client
        return
    import dask

    n = workers or os.cpu_count() or 1
    # every server of the local cluster on 127.0.0.1, its HTTP port any free one; the
    # nannies hand the config on to the worker processes
    with dask.config.set(QUIET_DASK), \
            LocalCluster(n_workers=n, threads_per_worker=1, processes=True, host="127.0.0.1",
                         dashboard_address="127.0.0.1:0", silence_logs=logging.ERROR) \
            as cluster, Client(cluster) as client:
        yield client
