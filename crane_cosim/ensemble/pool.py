"""Run a sweep: the samples of a spec on dask.distributed (or serially), into the table.

* Embedded cluster (default): ``LocalCluster(processes=True, threads_per_worker=1)``, one
  worker process per core (``workers``): one sample at a time per process, since the FMUs
  of a process share one interpreter.
* An existing cluster: ``scheduler="tcp://host:8786"`` (``dask scheduler`` and ``dask
  worker`` processes, dask-jobqueue, dask-kubernetes, ...). The workers need crane-cosim
  installed, not the SSP: its bytes travel with a worker plugin, unpacked once per worker.
* ``workers=0``: serially in this process, no Dask; also a sweep of fewer than
  :data:`SERIAL_BELOW` samples to run when ``workers`` is not given (None) and no scheduler:
  the worker processes' start would cost more than they save.

The embedded cluster's dashboard (Dask's, on Bokeh) listens on ``dashboard``
(:data:`DEFAULT_DASHBOARD`, loopback; :func:`dashboard_address` refuses another host unless
told ``insecure``: it has no authentication); its address is printed on a line of its own
(``dashboard: http://...``) before the progress bar starts and stays up as long as the sweep.

Reliability: a worker that dies mid-sample is replaced (by its nanny) and the scheduler
re-runs the sample elsewhere (``distributed.scheduler.allowed-failures`` times); a failing
task is retried ``retries`` times; every finished sample is journaled at once and the table
rewritten atomically (:mod:`.table`); SIGINT/SIGTERM stop the sweep cleanly, keeping every
finished sample, and re-running skips them.
"""

from __future__ import annotations

import hashlib
import logging
import os
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

from ..engine.files import atomic_write, zip_bytes
from .runner import METRICS, batch_size, run_sample
from .samples import expand, fmu_identity
from .spec import Spec, validate_spec
from .table import ResultsTable

__all__ = ["sweep", "SweepReport", "prepare", "MissingDependency", "Pool", "Interrupted",
           "EvaluationFailed", "dashboard_address", "SERIAL_BELOW", "DEFAULT_DASHBOARD"]

#: how long to wait for a cluster's workers before giving up, s
WORKER_TIMEOUT = 120.0
#: seconds to reach a ``--scheduler`` (a refused connection or a bad address fails at once)
CONNECT_TIMEOUT = 10.0
#: a sweep of fewer samples to run than this runs serially unless ``workers`` is given (or a
#: scheduler): starting the embedded cluster's worker processes costs more than they save
#: below it (measured: ``bench/sweep_breakeven.py``, docs/ensembles.md)
SERIAL_BELOW = 12
#: where the embedded cluster's dashboard listens unless told (Dask's usual port; another
#: one is taken if it is in use); ``off``: none
DEFAULT_DASHBOARD = "127.0.0.1:8787"


def dashboard_address(address: str | None, insecure: bool = False) -> str | None:
    """The embedded cluster's dashboard address (``HOST:PORT``, port 0: any free one) from
    ``--dashboard-address``; None for ``off``. ValueError (one line) for a malformed address,
    and for a host that is not loopback (127.0.0.0/8, ``::1``, ``localhost``) unless
    ``insecure``: the dashboard has no authentication and shows every task and worker."""
    import ipaddress

    if address is None:
        address = DEFAULT_DASHBOARD
    if address.strip().lower() == "off":
        return None
    host, sep, port = address.rpartition(":")
    host = host[1:-1] if host.startswith("[") and host.endswith("]") else host
    if not sep or not port.isdigit() or not 0 <= int(port) < 65536:
        raise ValueError(f"--dashboard-address {address!r}: expected HOST:PORT (port "
                         "0..65535; 0: any free port) or off")
    if host == "localhost":
        loopback = True
    else:
        try:
            loopback = ipaddress.ip_address(host).is_loopback
        except ValueError:
            loopback = False                 # a host name, or empty (every interface)
    if not loopback and not insecure:
        raise ValueError(f"--dashboard-address {address}: {host or 'every interface'} is not "
                         "loopback; the dashboard has no authentication: give --insecure to "
                         "serve it there anyway (or use 127.0.0.1:PORT and an SSH tunnel)")
    return f"[{host}]:{port}" if ":" in host else f"{host}:{port}"


def check_scheduler(address: str) -> None:
    """ValueError (one line) unless ``address`` (``tcp://HOST:PORT``) takes a TCP connection
    within :data:`CONNECT_TIMEOUT`: a refused connection, a port out of range or a host that
    does not resolve fail at once instead of after Dask's own two-minute wait."""
    import socket
    from urllib.parse import urlsplit

    u = urlsplit(address if "://" in address else f"tcp://{address}")
    try:
        host, port = u.hostname, u.port
    except ValueError:
        host, port = None, None
    if u.scheme not in ("tcp", "tls") or not host or port is None or not 0 < port < 65536:
        raise ValueError(f"--scheduler {address}: expected tcp://HOST:PORT (port 1..65535)")
    try:
        with socket.create_connection((host, port), timeout=CONNECT_TIMEOUT):
            pass
    except socket.gaierror:
        raise ValueError(f"--scheduler {address}: unknown host {host!r}") from None
    except ConnectionRefusedError:
        raise ValueError(f"--scheduler {address}: connection refused (no Dask scheduler "
                         "listens there)") from None
    except OSError as e:
        raise ValueError(f"--scheduler {address}: cannot connect within "
                         f"{CONNECT_TIMEOUT:g} s ({e.strerror or e})") from None
#: the table is rewritten at most this often while results arrive (and at the end), s
TABLE_INTERVAL = 2.0


class MissingDependency(RuntimeError):
    pass


@dataclass
class SweepReport:
    out: Path
    total: int                          # samples of the spec
    skipped: int                        # already in the table when the sweep started
    ran: int = 0                        # finished by this sweep
    refused: int = 0
    failed: dict = field(default_factory=dict)   # sample id -> error (not a refusal)
    interrupted: bool = False
    wall_s: float = 0.0
    dashboard: str | None = None
    columns: list = field(default_factory=list)
    #: where the samples ran: "serial" (this process), "cluster" (embedded LocalCluster) or
    #: "scheduler" (an existing cluster); None: nothing to run
    mode: str | None = None

    @property
    def complete(self) -> bool:
        return not self.interrupted and not self.failed


@dataclass
class Prepared:
    spec: Spec
    ssp: Path
    system: object
    fmus: dict
    samples: list
    columns: list


def prepare(spec: Spec, ssp: str | Path | None = None) -> Prepared:
    """Load the SSP, validate ``spec`` against it, expand the samples. The caller closes
    ``.system``."""
    from ..app.run import default_ssp
    from ..engine.system import load_system

    if ssp:
        path = Path(ssp)
    elif spec.ssp:                                 # relative to the spec file
        path = Path(spec.ssp)
        if not path.is_absolute() and spec.path is not None:
            path = spec.path.parent / path
    else:
        path = default_ssp(quiet=False)
    system = load_system(path)
    try:
        validate_spec(spec, system)
        fmus = fmu_identity(system)
        samples = expand(spec, system, fmus)
    except BaseException:
        system.close()
        raise
    columns = ["sample_id", *spec.varied, "seed", *METRICS]
    return Prepared(spec, path, system, fmus, samples, columns)


def sweep(spec: Spec, out: str | Path, *, ssp: str | Path | None = None,
          workers: int | None = None, scheduler: str | None = None,
          timeseries: bool = False, progress: bool | None = None, retries: int = 2,
          stop: Callable[[], bool] | None = None, log=None,
          dashboard: str | None = DEFAULT_DASHBOARD) -> SweepReport:
    """Run the samples of ``spec`` not yet in ``out``'s table; see the module docstring.
    ``stop()`` is polled (a signal flag): true ends the sweep early, keeping what finished.
    ``dashboard``: the embedded cluster's dashboard address (checked by
    :func:`dashboard_address`), None: none."""
    log = log or (lambda msg: print(msg, file=sys.stderr, flush=True))
    stop = stop or (lambda: False)
    t0 = time.perf_counter()
    _require_dask(serial=True)                  # pyarrow; dask.distributed once decided
    prep = prepare(spec, ssp)
    table = None
    try:
        table = ResultsTable(out, prep.columns)
        order = [s["id"] for s in prep.samples]
        todo = [s for s in prep.samples if s["id"] not in table]
        rep = SweepReport(Path(out), len(order), len(order) - len(todo), columns=prep.columns)
        log(f"sweep {spec.name}: {rep.total} samples, {rep.skipped} already in {out}, "
            f"{len(todo)} to run")
        serial = workers == 0 and scheduler is None
        if todo and workers is None and scheduler is None and len(todo) < SERIAL_BELOW:
            serial = True
            log(f"sweep {spec.name}: {len(todo)} samples run serially in this process (fewer "
                f"than {SERIAL_BELOW}: starting worker processes would cost more than they "
                "save; --workers N runs them on Dask)")
        if todo:
            rep.mode = "serial" if serial else "scheduler" if scheduler else "cluster"
            _require_dask(serial=serial)
        ts_dir = Path(out) / "timeseries"
        last_write = [time.monotonic()]

        def on_result(row: dict) -> None:
            data = row.pop("timeseries", None)
            row.pop("interrupted", None)
            if data is not None:
                ts_dir.mkdir(exist_ok=True)
                atomic_write(ts_dir / f"{row['sample_id']}.csv", data)
            if table.add(row):
                rep.ran += 1
                rep.refused += bool(row["refused"])
            if time.monotonic() - last_write[0] > TABLE_INTERVAL:
                table.write(order)
                last_write[0] = time.monotonic()

        bars = []

        def new_bar():
            """The progress bar, made once the pool's lines (the dashboard's) are out."""
            if not show_progress(progress):
                return None
            from tqdm import tqdm

            bars.append(tqdm(total=len(todo), unit="sample", desc=spec.name,
                             file=sys.stderr))
            return bars[-1]

        try:
            if todo and serial:
                _serial(todo, prep, timeseries, on_result, stop, rep, new_bar())
            elif todo:
                _distributed(todo, prep, workers, scheduler, timeseries, retries, on_result,
                             stop, rep, new_bar, log, dashboard)
        finally:
            for bar in bars:
                bar.close()
            n = table.write(order)
        rep.wall_s = time.perf_counter() - t0
        log(f"sweep {spec.name}: {n} of {rep.total} samples in {Path(out) / 'samples.parquet'}"
            f" ({rep.ran} run now, {rep.refused} refused by the model"
            + (f", {len(rep.failed)} failed" if rep.failed else "")
            + (", interrupted" if rep.interrupted else "") + f") in {rep.wall_s:.1f} s")
        return rep
    finally:
        if table is not None:
            table.close()
        prep.system.close()


def show_progress(progress: bool | None) -> bool:
    return sys.stderr.isatty() if progress is None else progress


def _serial(todo, prep, timeseries, on_result, stop, rep, bar) -> None:
    hook = (lambda ex: not stop(),)
    for s in todo:
        if stop():
            rep.interrupted = True
            return
        row = run_sample(s, prep.system.root, timeseries, hooks=hook)
        if row.get("interrupted"):
            rep.interrupted = True
            return
        on_result(row)
        if bar is not None:
            bar.update()


def _require_dask(serial: bool = False) -> None:
    try:
        import pyarrow  # noqa: F401 - the Parquet table, serial or not
        if not serial:
            import distributed  # noqa: F401
    except ImportError as e:
        raise MissingDependency(f"sweeps need dask.distributed and pyarrow ({e}): pip "
                                "install 'crane-cosim[ensemble]'" + ("" if serial else
                                " (or --workers 0 to run serially)")) from None


def _distributed(todo, prep, workers, scheduler, timeseries, retries, on_result, stop, rep,
                 new_bar, log, dashboard=DEFAULT_DASHBOARD) -> None:
    from distributed import as_completed

    with Pool(prep.ssp, prep.system.root, workers=workers, scheduler=scheduler,
              retries=retries, log=log, dashboard=dashboard) as pool:
        rep.dashboard = pool.dashboard
        bar = new_bar()
        client = pool.client
        futures = {}
        for batch in pool.batches(todo):
            fut = pool.submit_batch(batch, timeseries)
            futures[fut] = [s["id"] for s in batch]
        ac = as_completed(futures, with_results=True, raise_errors=False)
        while not ac.is_empty():
            if stop():
                rep.interrupted = True
                client.cancel(list(futures))
                return
            batch = ac.next_batch(block=False)
            if not batch:
                time.sleep(0.05)
                continue
            for fut, result in batch:
                if fut.status == "finished":
                    for row in result:
                        if "failed" in row:
                            rep.failed[row["sample_id"]] = row["failed"]
                            log(f"sample {row['sample_id']} failed: {row['failed']}")
                        else:
                            on_result(row)
                else:
                    err = result[1] if isinstance(result, tuple) and len(result) > 1 else result
                    for sid in futures[fut]:
                        rep.failed[sid] = f"{type(err).__name__}: {err}"
                        log(f"sample {sid} failed: {type(err).__name__}: "
                            f"{' '.join(str(err).split())}")
                if bar is not None:
                    bar.update(len(futures[fut]))


class Interrupted(Exception):
    """:meth:`Pool.evaluate` was stopped by its ``stop()`` before every sample finished."""


class EvaluationFailed(RuntimeError):
    """A sample failed (not a refusal of the model: a crash, a lost worker past its
    retries); ``str()`` names the sample."""


class Pool:
    """Where samples run, kept open between batches: an embedded ``LocalCluster``
    (``workers`` processes, one thread each; default one per core), an existing cluster
    (``scheduler``), or this process serially (``workers=0``, no Dask). The SSP travels to
    every worker once (:class:`~._dask.SSPUpload`).

    :meth:`evaluate` runs a batch and returns its rows in the batch's order: what a caller
    that needs all results of a batch before it goes on (a finite-difference Jacobian, an
    optimiser) uses; :func:`sweep` streams results as they come instead."""

    def __init__(self, ssp: str | Path, root: str | Path, *, workers: int | None = None,
                 scheduler: str | None = None, retries: int = 2, log=None,
                 dashboard: str | None = DEFAULT_DASHBOARD):
        self.ssp, self.root = Path(ssp), Path(root)
        self.dashboard_address = dashboard      # the embedded cluster's (None: none)
        self.workers, self.scheduler, self.retries = workers, scheduler, retries
        self.log = log or (lambda msg: print(msg, file=sys.stderr, flush=True))
        self.cluster = self.client = None
        self.dashboard = None
        self.digest = None

    @property
    def serial(self) -> bool:
        return self.workers == 0 and self.scheduler is None

    def __enter__(self) -> "Pool":
        if self.serial:
            return self
        try:
            from distributed import Client, LocalCluster

            from ._dask import SSPUpload
        except ImportError as e:
            raise MissingDependency(f"runs on Dask need dask.distributed ({e}): pip install "
                                    "'crane-cosim[ensemble]' (or --workers 0 to run "
                                    "serially)") from None
        data = zip_bytes(self.ssp, self.root)
        self.digest = hashlib.sha256(data).hexdigest()
        try:
            if self.scheduler:
                self.log(f"connecting to {self.scheduler}")
                check_scheduler(self.scheduler)
                self.client = Client(self.scheduler, timeout=f"{int(CONNECT_TIMEOUT)}s")
            else:
                import dask

                n = self.workers if self.workers else (os.cpu_count() or 1)
                # the statistical profiler samples the task's stack every 10 ms, taking the
                # GIL from the FMUs to do it: off in the embedded cluster (a cluster of one's
                # own, --scheduler, keeps its own settings)
                with dask.config.set({"distributed.worker.profile.enabled": False}):
                    self.cluster = LocalCluster(n_workers=n, threads_per_worker=1,
                                                processes=True,
                                                dashboard_address=self.dashboard_address,
                                                silence_logs=logging.ERROR)
                self.client = Client(self.cluster)
            self.dashboard = _dashboard_link(self.client)
            if self.dashboard:
                self.log(f"dashboard: {self.dashboard}")
            elif self.cluster is not None and self.dashboard_address is None:
                self.log("dashboard: off (--dashboard-address off)")
            else:
                self.log("dashboard: off" + ("" if _has_bokeh() else
                                             " (pip install 'crane-cosim[ensemble]': bokeh)"))
            self.client.register_plugin(SSPUpload(data, self.digest,
                                                  ignore_sigint=self.cluster is not None))
            self.client.wait_for_workers(1, timeout=WORKER_TIMEOUT)
        except BaseException:
            self.close()
            raise
        return self

    @property
    def n_workers(self) -> int:
        """Workers of the cluster now (the embedded cluster's number before it starts)."""
        if self.client is not None:
            try:
                return max(1, len(self.client.scheduler_info()["workers"]))
            except Exception:  # noqa: BLE001 - an unreachable scheduler: one worker
                return 1
        return self.workers or os.cpu_count() or 1

    def batches(self, samples: list[dict]) -> list[list[dict]]:
        """``samples`` cut into the tasks a worker runs in one go (:func:`~.runner.batch_size`:
        short samples share a task, so the scheduler's cost per sample stays small),
        in order."""
        n = batch_size(samples, self.n_workers)
        return [samples[i:i + n] for i in range(0, len(samples), n)]

    def submit_batch(self, samples: list[dict], timeseries: bool = False):
        """Samples run one after the other on one worker's kept instances, as a future of
        their rows (a sample that raised: ``{"sample_id", "failed"}``); not in serial mode."""
        from ._dask import run_batch_on_worker

        return self.client.submit(run_batch_on_worker, samples, self.digest, timeseries,
                                  self.retries, pure=False, retries=self.retries,
                                  key=f"crane-cosim-{samples[0]['id']}-{len(samples)}")

    def submit(self, sample: dict, timeseries: bool = False, key: str | None = None):
        """One sample as a future of its row (not in serial mode)."""
        from ._dask import run_on_worker

        kw = {"key": key} if key else {}
        return self.client.submit(run_on_worker, sample, self.digest, timeseries, pure=False,
                                  retries=self.retries, **kw)

    def evaluate(self, samples: list[dict], timeseries: bool = False,
                 stop: Callable[[], bool] | None = None) -> list[dict]:
        """Run ``samples`` (as :func:`~.runner.run_sample` takes them) and return their rows
        in the same order. A refusal of the model is a row (``refused``); a failed sample
        raises :class:`EvaluationFailed`; ``stop()`` true raises :class:`Interrupted`."""
        stop = stop or (lambda: False)
        if self.serial:
            hook = (lambda ex: not stop(),)
            rows = []
            for s in samples:
                if stop():
                    raise Interrupted()
                row = run_sample(s, self.root, timeseries, hooks=hook)
                if row.get("interrupted"):
                    raise Interrupted()
                rows.append(row)
            return rows
        from distributed import wait

        batches = self.batches(samples)
        futures = [self.submit_batch(b, timeseries) for b in batches]
        try:
            pending = futures
            while pending:
                if stop():
                    raise Interrupted()
                try:
                    wait(pending, timeout=0.2, return_when="FIRST_COMPLETED")
                except TimeoutError:
                    pass
                pending = [f for f in pending if not f.done()]
        except BaseException:
            self.client.cancel(futures)
            raise
        rows = []
        for b, f in zip(batches, futures):
            if f.status != "finished":
                err = f.exception()
                raise EvaluationFailed(f"sample {b[0]['id']} failed: {type(err).__name__}: "
                                       f"{' '.join(str(err).split())}")
            for row in f.result():
                if "failed" in row:
                    raise EvaluationFailed(f"sample {row['sample_id']} failed: "
                                           f"{row['failed']}")
                rows.append(row)
        return rows

    def close(self) -> None:
        if self.client is not None:
            try:
                self.client.close(timeout=10)
            except Exception:  # noqa: BLE001 - shutting down: nothing left to save
                pass
            self.client = None
        if self.cluster is not None:
            try:
                self.cluster.close(timeout=20)
            except Exception:  # noqa: BLE001
                pass
            self.cluster = None

    def __exit__(self, *exc) -> None:
        self.close()


def _dashboard_link(client) -> str | None:
    """The dashboard's address (None: the scheduler serves none). Dask's
    ``dashboard_link`` is formatted from a template even when there is no dashboard."""
    try:
        if "dashboard" not in client.scheduler_info().get("services", {}):
            return None
        return client.dashboard_link
    except Exception:  # noqa: BLE001 - no dashboard
        return None


def _has_bokeh() -> bool:
    import importlib.util

    return importlib.util.find_spec("bokeh") is not None
