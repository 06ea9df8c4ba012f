"""Benchmark of reading an interrogator peak log (issue 11, target ≥ 1e5 rows/s).

Problem: a 1 kHz log of 60 s (60 000 rows) from a 4-grating, 4-core instrument: a
timestamp column and 16 peak columns in nm (written with 4 decimals, as interrogators
do), channels in another order than the instrument's cores, 0.1 % empty cells (missing
peaks). Rows:

* ``fg.read_peak_log`` on the clean file (the vectorised path);
* the same file with one comment line in the middle (lines filtered first);
* a file with a text status column (not converted: ``usecols``);
* ``np.loadtxt`` of the clean file without empty cells, for reference.

Every figure is the median of ``--runs`` round-robin runs (one of each case per round),
measured in this run, with its ratio to ``np.loadtxt`` of the same rows.

Run: ``python benchmarks/bench_io.py [--runs 5] [--rows 60000]``.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np

import fbgfilter as fg

M, C = 4, 4


def _instrument():
    rod = fg.Rod(length=0.2, diameter=1.27e-3, youngs_modulus=83e9)
    fiber = fg.MulticoreFiber(np.array([0.06, 0.12, 0.16, 0.19]),
                              bragg_wavelength=[[1530.0, 1540.0, 1550.0, 1560.0]] * M)
    sensor = fg.Sensor(rod, fiber=fiber, noise_pm=1.0)
    peaks = fg.PeakMap([[f"CH{c + 1}_P{j + 1}" for c in range(C)] for j in range(M)],
                       time_column="t_ms", time_scale_s=1e-3)
    return sensor, peaks


def _write(path: Path, rows: int, rng, status: bool = False, comment: bool = False,
           holes: bool = True) -> Path:
    sensor, peaks = _instrument()
    wl = sensor.fiber.wavelengths(rng.normal(0, 2.0, (rows, M, 2)))
    order = [(j, c) for c in (2, 0, 3, 1) for j in range(M)]
    cols = np.column_stack([np.arange(rows) * 1.0] + [wl[:, j, c] for j, c in order])
    text = [f"{r[0]:.1f}," + ",".join(f"{v:.4f}" for v in r[1:]) for r in cols]
    if holes:
        for k in rng.choice(rows, size=max(1, rows * M * C // 1000), replace=True):
            cells = text[k].split(",")
            cells[1 + rng.integers(M * C)] = ""
            text[k] = ",".join(cells)
    if status:
        text = [t + ",OK" for t in text]
    if comment:
        text.insert(rows // 2, "# interrogator: channel 2 re-acquired")
    header = "t_ms," + ",".join(peaks.columns[j][c] for j, c in order) + \
        (",status" if status else "")
    path.write_text(header + "\n" + "\n".join(text) + "\n")
    return path


def _median_times(cases: dict, runs: int) -> dict:
    """Median wall time of each case; the cases run round-robin (one of each per round),
    so a change of machine load affects them alike."""
    for f in cases.values():
        f()
    times = {k: [] for k in cases}
    for _ in range(runs):
        for k, f in cases.items():
            t0 = time.perf_counter()
            f()
            times[k].append(time.perf_counter() - t0)
    return {k: float(np.median(v)) for k, v in times.items()}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--rows", type=int, default=60_000)
    args = ap.parse_args()
    rng = np.random.default_rng(0)
    sensor, peaks = _instrument()
    with tempfile.TemporaryDirectory() as tmp:
        d = Path(tmp)
        files = {
            "read_peak_log, clean (vectorised)": _write(d / "clean.csv", args.rows, rng),
            "read_peak_log, with a comment line": _write(d / "comment.csv", args.rows, rng,
                                                         comment=True),
            "read_peak_log, with a text status column": _write(d / "status.csv", args.rows,
                                                               rng, status=True),
        }
        full = _write(d / "full.csv", args.rows, rng, holes=False)
        cases = {label: (lambda p=path: fg.read_peak_log(p, sensor, peak_map=peaks))
                 for label, path in files.items()}
        ref = "np.loadtxt (no empty cells, no mapping), reference"
        cases[ref] = lambda: np.loadtxt(full, delimiter=",", skiprows=1)
        med = _median_times(cases, args.runs)
        print(f"peak log: {args.rows} rows × {1 + M * C} columns, median of {args.runs} "
              f"round-robin runs")
        for label, t in med.items():
            print(f"  {label:<52s} {t * 1e3:8.1f} ms  {args.rows / t:10.3g} rows/s  "
                  f"({t / med[ref]:.2f} × np.loadtxt)")


if __name__ == "__main__":
    main()
