"""Benchmark of ``fbgfilter live`` from stdin (issue 13): sustained rate and latency.

The console script runs as a subprocess, as a user runs it, reading CSV frames from a pipe
and writing one estimate line per frame (``--warmup 0 --timescale 0.3``: no warm-up
tuning, the rod-scale process noise). Two measurements per method:

* sustained: every frame written as fast as the pipe takes it; frames/s from the first
  frame written to the last estimate line read (the subprocess' import and compiled-kernel
  load happen before, while it answers the header line);
* paced at ``--rate`` (default 1 kHz, an interrogator's): frame k written at k / rate;
  latency per frame = the time its estimate line is read − the time it was written.
  Start-up: the first frame's latency (its snapshot fit starts the tracker, ~10 ms;
  ``fbgfilter live`` loads the compiled code before it answers the header line, else
  40–90 ms more) and the frames until the queue has drained (the first frame answered
  within 1 ms). Steady state: median, p99 and maximum over the
  frames after the first 0.5 s.

Beside them, the step rate of the same online tracker in this process
(``LiveEstimator.step`` on the parsed frames: no pipe, no parsing, no formatting), the
bound the pipe's overhead is measured against. Median of ``--runs`` runs.

Usage: ``python benchmarks/bench_live.py [--frames 3000] [--runs 3] [--rate 1000]``
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

import fbgfilter as fg
from fbgfilter import io, live
from fbgfilter.scenarios import simulate_scenario


def _lines(sim) -> list[bytes]:
    M = sim.stations.size
    header = ",".join(["t"] + [f"u{c + 1}_{j}" for j in range(M) for c in range(2)])
    rows = [",".join([repr(float(t))] + [repr(float(v)) for v in z])
            for t, z in zip(sim.times, sim.measurements)]
    return [(ln + "\n").encode() for ln in [header] + rows]


def _command() -> list[str]:
    exe = shutil.which("fbgfilter")
    return [exe] if exe else [sys.executable, "-c", "from fbgfilter.cli import main; "
                              "raise SystemExit(main())"]


def _run(cfg: Path, method: str, lines: list[bytes], rate: float | None):
    """One subprocess run: (seconds from first frame to last estimate, latencies (T,))."""
    T = len(lines) - 1
    proc = subprocess.Popen(_command() + ["live", "--config", str(cfg), "--method", method,
                                          "--warmup", "0", "--timescale", "0.3", "--quiet"],
                            stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, bufsize=0)
    arrived: list[float] = []

    def read():
        # chunks as they come, each line stamped when its chunk arrives (iterating the
        # unbuffered pipe would read it one byte per system call: ~400 per estimate
        # line, a cost of this benchmark's process on the same two cores)
        fd = proc.stdout.fileno()
        while True:
            chunk = os.read(fd, 1 << 16)
            if not chunk:
                break
            now = time.perf_counter()
            arrived.extend([now] * chunk.count(b"\n"))

    reader = threading.Thread(target=read, daemon=True)
    reader.start()
    sent = np.zeros(T)
    proc.stdin.write(lines[0])
    deadline = time.perf_counter() + 60.0
    while not arrived and time.perf_counter() < deadline:  # the header line: warm
        time.sleep(0.002)
    if not arrived:
        proc.kill()
        raise RuntimeError("no header line from fbgfilter live: "
                           + proc.stderr.read().decode(errors="replace"))
    start = time.perf_counter()
    for k in range(T):
        if rate is not None:
            wait = start + k / rate - time.perf_counter()
            if wait > 0:
                time.sleep(wait)
        sent[k] = time.perf_counter()
        proc.stdin.write(lines[k + 1])
    proc.stdin.close()
    proc.wait(timeout=120.0)
    reader.join(10.0)
    if proc.returncode != 0 or len(arrived) != T + 1:
        raise RuntimeError(f"fbgfilter live: exit {proc.returncode}, {len(arrived) - 1} of "
                           f"{T} lines: " + proc.stderr.read().decode(errors="replace"))
    out = np.array(arrived[1:])
    return out[-1] - sent[0], out - sent


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=3000)
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--rate", type=float, default=1000.0)
    args = ap.parse_args()
    # the reader thread must get the GIL as soon as a line arrives (default 5 ms
    # switch interval would be measured as the library's latency)
    sys.setswitchinterval(1e-4)
    sim = simulate_scenario("moving-contact", rng=np.random.default_rng(5),
                            frames=args.frames, rate=1000.0)
    lines = _lines(sim)
    T = args.frames
    with tempfile.TemporaryDirectory() as tmp:
        cfg = Path(tmp) / "live.toml"
        io.write_config(io.Config(rod=sim.rod, fiber=fg.MulticoreFiber(sim.stations),
                                  noise_std=sim.noise, loads="point:1", method="ekf"), cfg)
        print(f"fbgfilter live from stdin, {T} frames, {sim.stations.size} gratings, "
              f"curvature level, one point load, --warmup 0; median of {args.runs} runs")
        print(f"{'method':7s} {'step f/s':>9s} {'sustained f/s':>14s} {'/ step':>7s}  "
              f"at {args.rate:.0f} Hz: start-up {'ms':>5s} {'drained':>8s}   steady "
              f"{'median':>7s} {'p99':>7s} {'max':>7s} ms")
        for method in ("ekf", "ukf"):
            steps = []
            for _ in range(args.runs):
                est = live.LiveEstimator(sim.sensor, method, loads=sim.load_model,
                                         timescale=0.3)
                t0 = time.perf_counter()
                for t, z in zip(sim.times, sim.measurements):
                    est.step(t, z)
                steps.append(T / (time.perf_counter() - t0))
            sustained = [T / _run(cfg, method, lines, None)[0] for _ in range(args.runs)]
            runs = [_run(cfg, method, lines, args.rate)[1] for _ in range(args.runs)]
            steady = [x[int(0.5 * args.rate):] for x in runs]
            first = np.median([x[0] for x in runs]) * 1e3
            drained = np.median([int(np.argmax(x < 1e-3)) if (x < 1e-3).any() else x.size
                                 for x in runs])
            med = np.median([np.median(x) for x in steady]) * 1e3
            p99 = np.median([np.percentile(x, 99) for x in steady]) * 1e3
            mx = np.median([np.max(x) for x in steady]) * 1e3
            s, r = float(np.median(steps)), float(np.median(sustained))
            print(f"{method:7s} {s:9.0f} {r:14.0f} {r / s:7.2f}  "
                  f"{'':>11s}{first:8.1f} {drained:8.0f}   {'':>6s}{med:7.3f} {p99:7.3f} "
                  f"{mx:7.3f}")
        print("targets (issue 13): sustained >= 5000 (ekf), >= 3000 (ukf) frames/s; "
              "p99 latency <= 1 ms at 1 kHz")


if __name__ == "__main__":
    main()
