"""Benchmark of `fbgfilter batch` (issue 13): wall time of many recordings on 1 and 2
workers of a local process pool, and on a Dask cluster of 1 and 2 workers on loopback,
with the serial (in-process) run as the baseline measured in the same run.

Pool rows: "pool, N workers" starts (and warms) its pool in every run, as one
``fbgfilter batch --workers N`` command does; "warm pool, N workers" runs on a
:class:`fbgfilter.batch.WorkerPool` started once before the timed runs, as the Dask rows
run on a cluster started once.

Each recording is the demo scenario ("moving-contact", 20 gratings, 100 Hz) simulated
with its own seed; every run estimates all of them with the same method and the same
process model (``--process-from`` semantics: the process is read from the first run's
estimates so that tuning does not dominate, as in a study that reuses one tuned
process), so the runs differ only in how the work is spread. Runs alternate between
the configurations and the figure is the median of ``--runs`` runs.

Run: ``python benchmarks/bench_batch.py [--recordings 8] [--frames 1000] [--runs 3]
[--method ekf] [--no-dask]``.
"""

from __future__ import annotations

import argparse
import shutil
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from fbgfilter import batch, cli, read_process


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class LoopbackCluster:
    """A real Dask cluster on loopback: a scheduler and ``n`` single-threaded workers
    started as processes with dask's own commands, stopped on exit."""

    def __init__(self, n: int) -> None:
        self.n = n
        self.procs: list[subprocess.Popen] = []
        self.address = ""

    def __enter__(self) -> "LoopbackCluster":
        from distributed import Client
        port = _free_port()
        self.address = f"tcp://127.0.0.1:{port}"
        dask = [sys.executable, "-m", "distributed.cli.dask_scheduler"]
        self.procs.append(subprocess.Popen(
            dask + ["--host", "127.0.0.1", "--port", str(port), "--no-dashboard"],
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        self.procs.append(subprocess.Popen(
            [sys.executable, "-m", "distributed.cli.dask_worker", self.address,
             "--nworkers", str(self.n), "--nthreads", "1", "--no-dashboard"],
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        deadline = time.time() + 120
        while True:
            try:
                with Client(self.address, timeout=5) as c:
                    if len(c.scheduler_info()["workers"]) >= self.n:
                        break
            except OSError:
                pass
            if time.time() > deadline:
                raise RuntimeError("the loopback Dask cluster did not start in 120 s")
            time.sleep(0.5)
        return self

    def __exit__(self, *exc) -> None:
        for p in reversed(self.procs):
            p.terminate()
        for p in self.procs:
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                p.kill()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--recordings", type=int, default=8)
    ap.add_argument("--frames", type=int, default=1000)
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--method", default="ekf")
    ap.add_argument("--no-dask", action="store_true")
    args = ap.parse_args()

    tmp = Path(tempfile.mkdtemp(prefix="bench_batch_"))
    try:
        recs = []
        for i in range(args.recordings):
            rec = tmp / f"rec{i}.csv"
            assert cli.main(["simulate", "moving-contact", "--frames", str(args.frames),
                             "--seed", str(i), "--out", str(rec)]) == 0
            recs.append(rec)
        cfg = recs[0].with_suffix(".toml")
        first = tmp / "first.csv"
        assert cli.main(["estimate", str(recs[0]), "--config", str(cfg), "--method",
                         args.method, "--out", str(first), "--quiet"]) == 0
        options = batch.BatchOptions(method=args.method,
                                     extra={"process": read_process(first)})

        def run(workers=None, scheduler=None, pool=None):
            out = Path(tempfile.mkdtemp(dir=tmp))
            t0 = time.perf_counter()
            items = cli.batch_estimate(recs, cfg, out, options, workers=workers,
                                       scheduler=scheduler, pool=pool)
            dt = time.perf_counter() - t0
            assert all(it.ok for it in items), [it.error for it in items if not it.ok]
            return dt

        configs = {"serial (in process)": dict(workers=0),
                   "pool, 1 worker": dict(workers=1),
                   "pool, 2 workers": dict(workers=2)}
        times: dict[str, list[float]] = {k: [] for k in configs}
        run(workers=2)  # warm the numba cache on disk and the page cache
        for _ in range(args.runs):
            for name, kw in configs.items():
                times[name].append(run(**kw))
        for n in (1, 2):
            name = f"warm pool, {n} worker{'s' if n > 1 else ''}"
            times[name] = []
            with batch.WorkerPool(n) as pool:
                for _ in range(args.runs):
                    times[name].append(run(pool=pool))
        if not args.no_dask:
            for n in (1, 2):
                name = f"dask loopback, {n} worker{'s' if n > 1 else ''}"
                times[name] = []
                with LoopbackCluster(n) as cluster:
                    run(scheduler=cluster.address)  # workers load the kernel cache once
                    for _ in range(args.runs):
                        times[name].append(run(scheduler=cluster.address))

        frames = args.recordings * args.frames
        base = float(np.median(times["serial (in process)"]))
        print(f"{args.recordings} recordings × {args.frames} frames, method {args.method}, "
              f"process reused, median of {args.runs} runs")
        print(f"{'configuration':<28}{'wall s':>9}{'frames/s':>11}{'vs serial':>11}")
        for name, ts in times.items():
            m = float(np.median(ts))
            print(f"{name:<28}{m:>9.2f}{frames / m:>11.0f}{base / m:>10.2f}×")
        for kind in ("pool", "warm pool", "dask loopback"):
            one = [v for k, v in times.items() if k.startswith(kind + ",") and "1 worker" in k]
            two = [v for k, v in times.items() if k.startswith(kind + ",") and "2 workers" in k]
            if one and two:
                print(f"speed-up of 2 workers over 1 ({kind}): "
                      f"{np.median(one[0]) / np.median(two[0]):.2f}×")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
