"""`fbgfilter estimate --loads auto` on a changing set of loads, through the command line.

``one-two-one`` (default): a steady 0.2 N contact at 0.35 L; a second 0.15 N contact at
0.75 L is present during the middle third of the recording (force exactly 0 outside:
absent). ``appear-disappear``: the built-in scenario (a 0.25 N contact fades out, is
absent, returns as 0.30 N elsewhere; 1 -> 0 -> 1). Default rod, 20 gratings, curvature
noise 0.02 1/m. For each method the command line's estimates are
read back and scored: the share of the frames with the right number of loads (all
frames, and those farther than 0.3 s from a change), the force and location RMSE of the
loads where the count is right, and the wall time of the command.

Run from the repository root: ``PYTHONPATH=$PWD python benchmarks/bench_cli_changing_set.py
[--recording one-two-one|appear-disappear] [--frames N] [--rate HZ]
[--methods ekf,ukf-rts,snapshot]``.
"""

from __future__ import annotations

import argparse
import contextlib
import io as stdio
import tempfile
import time
from pathlib import Path

import numpy as np

import fbgfilter as fg
from fbgfilter import cli, io
from fbgfilter.scenarios import DEFAULT_ROD
from fbgfilter.simulate import simulate_recording


def one_two_one(frames: int, rate: float, rng: np.random.Generator):
    """The recording, its configuration and the true count per frame."""
    L = DEFAULT_ROD.length
    stations = np.linspace(0.005, L - 0.005, 20)
    t = np.arange(frames) / rate
    third = (t >= t[-1] / 3) & (t < 2 * t[-1] / 3)
    lm = fg.LoadModel.from_spec("point:2", L)
    truth = np.zeros((frames, 6))
    truth[:, 0], truth[:, 1], truth[:, 2] = 0.35 * L, 0.2 * np.cos(0.4), 0.2 * np.sin(0.4)
    truth[:, 3] = 0.75 * L
    truth[third, 4], truth[third, 5] = 0.15 * np.cos(2.0), 0.15 * np.sin(2.0)
    rec = simulate_recording(DEFAULT_ROD, stations, lm, truth, t, 0.02, rng)
    config = io.Config(rod=DEFAULT_ROD, fiber=fg.MulticoreFiber(stations), noise_std=0.02,
                       loads="auto", method="ekf")
    return rec, config, truth, 1 + third.astype(int)


def appear_disappear(frames: int, rate: float, rng: np.random.Generator):
    """The built-in scenario as the same tuple (truth point:1; absent = zero force)."""
    from fbgfilter.scenarios import simulate_scenario

    sim = simulate_scenario("appear-disappear", rng=rng, frames=frames, rate=rate)
    config = io.Config(rod=sim.rod, fiber=fg.MulticoreFiber(sim.stations),
                       noise_std=sim.noise, loads="auto", method="ekf")
    truth = np.asarray(sim.truth)
    return sim, config, truth, (np.hypot(truth[:, 1], truth[:, 2]) > 0).astype(int)


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--recording", choices=("one-two-one", "appear-disappear"),
                   default="one-two-one")
    p.add_argument("--frames", type=int, default=400)
    p.add_argument("--rate", type=float, default=100.0)
    p.add_argument("--methods", default="ekf,ukf-rts,snapshot")
    args = p.parse_args(argv)
    make = one_two_one if args.recording == "one-two-one" else appear_disappear
    rec, config, truth, count = make(args.frames, args.rate, np.random.default_rng(7))
    t = rec.times
    changes = t[np.flatnonzero(np.diff(count)) + 1]
    far = np.all(np.abs(t[:, None] - changes[None, :]) > 0.3, axis=1)
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        io.write_recording(folder / "rec.csv", rec.times, curvature=rec.data)
        io.write_config(config, folder / "rec.toml")
        print(f"{args.recording}, {args.frames} frames at {args.rate:g} Hz; {far.sum()} "
              f"frames farther than 0.3 s from a change")
        print(f"{'method':<10} {'count right':>12} {'(far)':>8} {'force RMSE [mN]':>16} "
              f"{'loc RMSE [mm]':>14} {'seconds':>8}")
        for method in args.methods.split(","):
            out = folder / f"{method}.csv"
            start = time.perf_counter()
            with contextlib.redirect_stdout(stdio.StringIO()):
                status = cli.main(["estimate", str(folder / "rec.csv"), "--config",
                                   str(folder / "rec.toml"), "--method", method,
                                   "--loads", "auto", "--out", str(out), "--quiet"])
            seconds = time.perf_counter() - start
            if status:
                print(f"{method:<10} failed ({status})")
                continue
            s = io.read_estimates(out)
            right = s.n_loads == count
            # where the count is right, the present true loads in order of location
            # against the estimate's slots (present loads are ordered by location)
            f_err, s_err = [], []
            for k in np.flatnonzero(right & far):
                loads = [(truth[k, 3 * j], np.hypot(*truth[k, 3 * j + 1:3 * j + 3]))
                         for j in range(truth.shape[1] // 3)]
                loads = sorted((ld for ld in loads if ld[1] > 0), key=lambda ld: ld[0])
                for j, (loc, force) in enumerate(loads):
                    f_err.append(s.magnitudes[k, j] - force)
                    s_err.append(s.locations[k, j] - loc)
            print(f"{method:<10} {100 * right.mean():11.1f}% {100 * right[far].mean():7.1f}% "
                  f"{1e3 * np.sqrt(np.mean(np.square(f_err))):16.2f} "
                  f"{1e3 * np.sqrt(np.mean(np.square(s_err))):14.2f} {seconds:8.1f}")


if __name__ == "__main__":
    main()
