"""Many recordings at once: a local pool of processes or a Dask distributed cluster.

``fbgfilter batch REC1.csv REC2.csv … --config C.toml --out DIR`` estimates every recording
with the options of ``fbgfilter estimate`` and writes one estimates file per input
(``DIR/<recording stem>_<method>.csv`` with its ``.npz``) plus a summary table
(``DIR/batch_summary.csv``). This module is the distribution of that work:
:func:`run_batch` runs a per-recording function (the CLI's
:func:`fbgfilter.cli.estimate_file`; from Python ``fbgfilter.cli.batch_estimate``) in this
process, on a local pool or on a Dask cluster.

Where the work runs:

* ``workers=0`` — in this process, one recording after the other (the reference);
* ``workers=N`` (default: the machine's cores) — a local pool of N processes;
* ``scheduler="tcp://HOST:PORT"`` — an existing Dask distributed cluster, started by the
  user with dask's own ``dask scheduler`` and ``dask worker`` commands (the optional
  extra ``pip install "fbgfilter[dask]"``).

Data: the workers **read the recordings and the configuration from, and write the
estimates to, a filesystem they share with the client** (the paths are sent, not the
data); the client receives only the summary rows. On a cluster use paths that every
worker sees (a shared or network drive).

Identical results: every worker (and the in-process run) limits the BLAS and OpenMP
thread pools to one thread (``threadpoolctl``), so the linear algebra sums in the same
order everywhere and a batch gives the serial run's numbers to the last digit. Each
worker process loads the compiled rod solver from numba's on-disk cache once, when it
starts (:func:`prepare_worker`), not per recording. A recording that fails is reported
in its summary row with a one-line reason; the others finish.

The local pool (:class:`WorkerPool`) starts all its processes at once and warms them in
parallel — import, numba cache load and a tiny solve — before any recording is sent,
then dispatches the recordings largest file first (so that a long recording does not
start last and leave the other workers idle at the end). ``run_batch(workers=N)``
starts one for the call; a :class:`WorkerPool` kept open and passed as ``pool=`` serves
many batches without starting again (``with WorkerPool(2) as pool: run_batch(...,
pool=pool)``), as a running Dask cluster does.
"""

from __future__ import annotations

import csv
import os
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass, field
from multiprocessing import get_context
from pathlib import Path
from typing import Any, Callable, Iterable, Mapping, Sequence

__all__ = ["BatchOptions", "BatchItem", "WorkerPool", "prepare_worker", "run_batch",
           "write_summary", "SUMMARY_NAME"]

#: name of the summary table written next to the estimates
SUMMARY_NAME = "batch_summary.csv"
_THREAD_VARS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS",
                "NUMBA_NUM_THREADS")


@dataclass(frozen=True)
class BatchOptions:
    """The estimation options of every recording (those of ``fbgfilter estimate``).

    Attributes
    ----------
    method : str, optional
        Estimation method; default the configuration's.
    loads : str, optional
        Load-model spec; default the configuration's.
    process : str, optional
        Process kind of the trackers ("auto", "random_walk", "constant_velocity").
    lag : float, optional
        Smoother lag of "fixed-lag", s.
    tune_frames : int, optional
        Frames the process tuning scores.
    no_temperature : bool
        Wavelength recordings: no dT state.
    extra : mapping
        Further keyword arguments of :func:`fbgfilter.cli.estimate_recording`.
    """

    method: str | None = None
    loads: str | None = None
    process: str | None = None
    lag: float | None = None
    tune_frames: int | None = None
    no_temperature: bool = False
    extra: Mapping[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class BatchItem:
    """One summary row: a recording and what became of it.

    ``error`` is None on success, else the one-line reason (and ``estimates`` None).
    Accuracy columns are NaN without a truth in the recording.
    """

    recording: str
    estimates: str | None
    method: str
    frames: int
    seconds: float
    force_rmse: float = float("nan")
    location_rmse: float = float("nan")
    coverage: float = float("nan")
    error: str | None = None

    @property
    def ok(self) -> bool:
        return self.error is None


def _pin_threads() -> None:
    """One BLAS / OpenMP thread in this process (identical sums everywhere)."""
    for name in _THREAD_VARS:
        os.environ[name] = "1"
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:  # pragma: no cover - a dependency
        return
    threadpool_limits(limits=1)


def prepare_worker() -> str:
    """Set up a worker process: one BLAS thread, the compiled rod solver loaded from
    numba's cache (a tiny solve), so no recording pays for it. Returns the process id as
    text (what a Dask ``client.run`` reports per worker)."""
    _pin_threads()
    import fbgfilter as fg

    rod = fg.Rod(length=0.2, diameter=1e-3, youngs_modulus=60e9)
    fg.solve_static(rod, [fg.PointLoad(0.1, (0.01, 0.0, 0.0))], [0.05, 0.15],
                    jacobian=True)
    return str(os.getpid())


def _worker_pid(pause: float) -> int:
    """The worker's process id, after ``pause`` s (so that every worker of a warm-up
    round takes one task)."""
    time.sleep(pause)
    return os.getpid()


class WorkerPool:
    """A local pool of warm worker processes for :func:`run_batch`, started once.

    All ``workers`` processes are spawned at once and each runs :func:`prepare_worker`
    (one BLAS thread, ``import fbgfilter``, the compiled rod solver loaded from numba's
    cache, a tiny solve) in parallel with the others; the constructor returns when every
    one of them is warm. Use it as a context manager (or call :meth:`close`).

    Parameters
    ----------
    workers : int
        Processes, ≥ 1.
    timeout : float
        Seconds to wait for the workers to be warm (RuntimeError after).
    """

    def __init__(self, workers: int, timeout: float = 300.0) -> None:
        if isinstance(workers, bool) or int(workers) != workers or workers < 1:
            raise ValueError(f"workers must be a positive integer, got {workers!r}")
        self.workers = int(workers)
        # the environment is inherited by the spawned workers before numpy loads its BLAS
        saved = {k: os.environ.get(k) for k in _THREAD_VARS}
        for k in _THREAD_VARS:
            os.environ[k] = "1"
        try:
            self._pool = ProcessPoolExecutor(max_workers=self.workers,
                                             mp_context=get_context("spawn"),
                                             initializer=prepare_worker)
            #: process ids of the warm workers
            self.pids = self._warm(float(timeout))
        except BaseException:
            self._pool.shutdown(wait=False, cancel_futures=True)
            raise
        finally:
            for k, v in saved.items():
                if v is None:
                    os.environ.pop(k, None)
                else:
                    os.environ[k] = v

    def _warm(self, timeout: float) -> tuple[int, ...]:
        # one task per worker spawns every process at once (each runs prepare_worker as
        # its initializer, in parallel); a worker that was warm first may take a second
        # task, so rounds repeat until every process has answered
        deadline = time.monotonic() + timeout
        pids: set[int] = set()
        pause = 0.0
        while len(pids) < self.workers:
            if time.monotonic() > deadline:
                raise RuntimeError(f"only {len(pids)} of {self.workers} batch workers "
                                   f"started in {timeout:.0f} s")
            futures = [self._pool.submit(_worker_pid, pause) for _ in range(self.workers)]
            pids.update(f.result(timeout=max(1.0, deadline - time.monotonic()))
                        for f in futures)
            pause = 0.05
        return tuple(sorted(pids))

    def map_largest_first(self, work: Callable[..., BatchItem], paths: list[str], cfg: str,
                          out: str, options: "BatchOptions",
                          done: Callable[[BatchItem], None]) -> list[BatchItem]:
        """``work`` on every path, the largest files first; the items in the order of
        ``paths`` (``done`` called as each completes)."""
        order = sorted(range(len(paths)), key=lambda i: -_size(paths[i]))
        futures = {self._pool.submit(work, paths[i], cfg, out, options): i for i in order}
        items: list[BatchItem | None] = [None] * len(paths)
        for f in as_completed(futures):
            items[futures[f]] = f.result()
            done(items[futures[f]])
        return [it for it in items if it is not None]

    def close(self) -> None:
        """Stop the worker processes."""
        self._pool.shutdown(wait=True, cancel_futures=True)

    def __enter__(self) -> "WorkerPool":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _size(path: str) -> int:
    try:
        return os.path.getsize(path)
    except OSError:
        return 0


def _check_names(recordings: Sequence[Path], out_dir: Path) -> None:
    stems = [r.stem for r in recordings]
    dup = sorted({s for s in stems if stems.count(s) > 1})
    if dup:
        raise ValueError(f"recordings with the same name would overwrite each other's "
                         f"estimates in {out_dir}: {', '.join(dup)}; rename them or run "
                         f"them into separate folders")


def run_batch(recordings: Iterable[str | os.PathLike], config: str | os.PathLike,
              out_dir: str | os.PathLike, options: BatchOptions = BatchOptions(), *,
              work: Callable[..., BatchItem], workers: int | None = None,
              scheduler: str | None = None, pool: WorkerPool | None = None,
              on_done: Callable[[BatchItem], None] | None = None) -> list[BatchItem]:
    """Run ``work`` on many recordings; results are identical to a serial run.

    Parameters
    ----------
    recordings : iterable of path-like
        Recording CSVs (on a filesystem the workers share).
    config : path-like
        The configuration TOML of all of them.
    out_dir : path-like
        Folder of the estimates and the summary (created if missing).
    options : BatchOptions
    work : callable
        ``work(recording, config, out_dir, options) -> BatchItem``, a module-level
        function (it is sent to the workers by reference), e.g.
        :func:`fbgfilter.cli.estimate_file`; it must not raise for a bad recording.
    workers : int, optional
        0: in this process; N ≥ 1: a local pool of N processes (default: the cores).
        Not with ``scheduler``.
    scheduler : str, optional
        Address of a running Dask scheduler, e.g. "tcp://127.0.0.1:8786".
    pool : WorkerPool, optional
        A warm local pool to run on (kept open by the caller, for many batches); not
        with ``workers`` or ``scheduler``.
    on_done : callable, optional
        Called with each BatchItem as it completes (progress).

    Returns
    -------
    list of BatchItem, in the order of ``recordings``.
    """
    recs = [Path(r) for r in recordings]
    if not recs:
        raise ValueError("no recordings given")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    _check_names(recs, out)
    cfg = str(Path(config).resolve())
    paths = [str(r.resolve()) for r in recs]
    done = on_done or (lambda item: None)
    if pool is not None:
        if workers is not None or scheduler is not None:
            raise ValueError("give pool (a warm local pool), workers or scheduler, not "
                             "several")
        items = pool.map_largest_first(work, paths, cfg, str(out.resolve()), options, done)
    elif scheduler is not None:
        if workers is not None:
            raise ValueError("give workers (a local pool) or scheduler (a Dask cluster), "
                             "not both")
        items = _run_dask(work, scheduler, paths, cfg, str(out.resolve()), options, done)
    elif workers == 0:
        _pin_threads()
        items = []
        for p in paths:
            items.append(work(p, cfg, out, options))
            done(items[-1])
    else:
        n = (os.cpu_count() or 1) if workers is None else int(workers)
        if n < 1:
            raise ValueError(f"workers must be >= 0, got {workers}")
        items = _run_pool(work, n, paths, cfg, str(out.resolve()), options, done)
    write_summary(out / SUMMARY_NAME, items)
    return items


def _run_pool(work: Callable[..., BatchItem], n: int, paths: list[str], cfg: str, out: str,
              options: BatchOptions, done: Callable[[BatchItem], None]) -> list[BatchItem]:
    with WorkerPool(min(n, len(paths))) as pool:
        return pool.map_largest_first(work, paths, cfg, out, options, done)


def _run_dask(work: Callable[..., BatchItem], scheduler: str, paths: list[str], cfg: str, out: str, options: BatchOptions,
              done: Callable[[BatchItem], None]) -> list[BatchItem]:
    try:
        from distributed import Client, as_completed
    except ImportError:
        raise ImportError("--scheduler needs Dask distributed: pip install "
                          "\"fbgfilter[dask]\"") from None
    try:
        client = Client(scheduler, timeout="10s")
    except (OSError, TimeoutError) as err:
        raise ConnectionError(f"cannot reach the Dask scheduler at {scheduler} ({err}); "
                              f"start one with `dask scheduler` and workers with "
                              f"`dask worker {scheduler}`") from None
    try:
        if not client.scheduler_info().get("workers"):
            client.wait_for_workers(1, timeout=30)
        client.run(prepare_worker)
        # the largest files first (Dask runs tasks of equal priority in submission order)
        order = sorted(range(len(paths)), key=lambda i: -_size(paths[i]))
        futures = client.map(work, [paths[i] for i in order], config=cfg, out_dir=out,
                             options=options, pure=False)
        index = {f.key: i for i, f in zip(order, futures)}
        items: list[BatchItem | None] = [None] * len(paths)
        for f in as_completed(futures):
            item = f.result()
            items[index[f.key]] = item
            done(item)
        return [it for it in items if it is not None]
    finally:
        client.close()


def write_summary(path: str | os.PathLike, items: Sequence[BatchItem]) -> Path:
    """The summary table as CSV: one row per recording (columns of :class:`BatchItem`),
    accuracy in mN, mm and %."""
    p = Path(path)
    cols = ["recording", "estimates", "method", "frames", "seconds", "force_rmse_mN",
            "location_rmse_mm", "coverage_pct", "error"]
    with open(p, "w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh)
        w.writerow(cols)
        for it in items:
            w.writerow([it.recording, it.estimates or "", it.method, it.frames,
                        f"{it.seconds:.3f}", f"{1e3 * it.force_rmse:.6g}",
                        f"{1e3 * it.location_rmse:.6g}", f"{100 * it.coverage:.4g}",
                        it.error or ""])
    return p
