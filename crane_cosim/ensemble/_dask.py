"""What the Dask workers import: the SSP upload plugin and the task function.

Importing this module imports dask.distributed but neither ``crane_fmu`` nor ``wind_fmu``.
"""

from __future__ import annotations

import io
import os
import shutil
import zipfile
from pathlib import Path

from distributed import WorkerPlugin

__all__ = ["SSPUpload", "run_on_worker", "run_batch_on_worker"]

#: digest -> unpacked SSP folder on this worker
_UPLOADED: dict[str, Path] = {}


class SSPUpload(WorkerPlugin):
    """Carries the SSP's bytes to every worker (those that join later too, e.g. a worker
    restarted after a crash) and unpacks them once into the worker's local directory: no
    shared file system is needed."""

    def __init__(self, data: bytes, digest: str, ignore_sigint: bool = False):
        self.data, self.digest = data, digest
        self.ignore_sigint = ignore_sigint
        self.name = f"crane-cosim-ssp-{digest[:16]}"

    def setup(self, worker):
        if self.ignore_sigint:
            # a worker of the embedded cluster shares the terminal's process group: Ctrl-C is
            # for the sweep, which stops and closes the cluster itself
            import signal
            import threading

            if threading.current_thread() is threading.main_thread():
                signal.signal(signal.SIGINT, signal.SIG_IGN)
        root = Path(worker.local_directory) / self.name
        if not (root / "SystemStructure.ssd").exists():
            tmp = root.with_name(f"{root.name}.tmp-{os.getpid()}")
            shutil.rmtree(tmp, ignore_errors=True)
            with zipfile.ZipFile(io.BytesIO(self.data)) as z:
                z.extractall(tmp)
            shutil.rmtree(root, ignore_errors=True)
            os.replace(tmp, root)
        _UPLOADED[self.digest] = root

    def teardown(self, worker):
        _UPLOADED.pop(self.digest, None)


def run_on_worker(sample: dict, digest: str, timeseries: bool) -> dict:
    """The task: one sample on the SSP uploaded under ``digest``."""
    from .runner import run_sample

    root = _UPLOADED.get(digest)
    if root is None:
        raise RuntimeError(f"the SSP {digest[:16]} was not uploaded to this worker")
    row = run_sample(sample, root, timeseries)
    import resource

    row["worker_pid"] = os.getpid()                 # journal only (not a table column)
    row["worker_max_rss_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    return row


def run_batch_on_worker(samples: list, digest: str, timeseries: bool, retries: int = 0) -> list:
    """The task of a batch: its samples one after the other on the SSP uploaded under
    ``digest`` (:func:`~.runner.run_batch`: the worker's kept instances), their rows in
    order; a sample that raised is ``{"sample_id": ..., "failed": "Type: message"}``."""
    from .runner import run_batch

    root = _UPLOADED.get(digest)
    if root is None:
        raise RuntimeError(f"the SSP {digest[:16]} was not uploaded to this worker")
    rows = run_batch(samples, root, timeseries, retries=retries)
    import resource

    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    for row in rows:
        row["worker_pid"] = os.getpid()             # journal only (not table columns)
        row["worker_max_rss_mb"] = rss
    return rows
