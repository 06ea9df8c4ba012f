"""Regenerate the example instrument file and peak log of docs/file-formats.md.

Run from the repository root: ``python docs/examples/make_examples.py``. A 0.2 m,
1.27 mm needle (E = 83 GPa) with three single-core fibres in grooves at
0°, 120°, 240° and four active areas at irregular stations, calibrated on a simulated jig;
the interrogator logs 1 kHz, one optical channel per fibre, peaks in grating order from the
base, channels written in the order 3, 1, 2 and one status column.
"""

from pathlib import Path

import numpy as np

import fbgfilter as fg

HERE = Path(__file__).parent
STATIONS = np.array([0.062, 0.118, 0.157, 0.186])
REFERENCE = np.array([[1529.952, 1540.071, 1549.938],
                      [1532.044, 1542.013, 1552.106],
                      [1534.117, 1544.089, 1554.052],
                      [1536.005, 1546.121, 1556.097]])


def main() -> None:
    rng = np.random.default_rng(2026)
    rod = fg.Rod(length=0.2, diameter=1.27e-3, youngs_modulus=83e9, poisson_ratio=0.33)
    # three single-core fibres glued 0.4 mm off the axis
    fiber = fg.MulticoreFiber(STATIONS, core_radii=0.4e-3, center_core=False,
                              bragg_wavelength=REFERENCE)
    u = rng.uniform(-2.0, 2.0, (120, 4, 2))                       # jig curvatures, 1/m
    wl = fiber.wavelengths(u) + rng.normal(0.0, 2e-3, (120, 4, 3))
    cal = fg.calibrate(wl, u, reference=REFERENCE, common_mode="mean", noise_pm=2.0)
    sensor = fg.Sensor(rod, STATIONS, calibration=cal, noise_pm=2.0)
    # log columns: CH<channel>_P<peak>, channel c + 1 = fibre c, peak j + 1 = grating j
    peaks = fg.PeakMap([[f"CH{c + 1}_P{j + 1}" for c in range(3)] for j in range(4)],
                       time_column="timestamp_ms", time_scale_s=1e-3)
    fg.write_instrument(HERE / "needle_instrument.toml", sensor, peak_map=peaks,
                        name="4-AA needle, 3 single-core fibres (example)")
    # a short log: a tip load growing from 0 to 20 mN
    load = fg.LoadModel.from_spec("point:1", rod.length)
    model = fg.Sensor(rod, fiber=fiber, noise_pm=2.0, temperature=False).model(load)
    channel_order = [2, 0, 1]
    header = ["timestamp_ms"] + [f"CH{c + 1}_P{j + 1}" for c in channel_order
                                 for j in range(4)] + ["status"]
    lines = ["# interrogator peak log (example): timestamp in ms, peaks in nm",
             ",".join(header)]
    for k in range(12):
        f = 0.02 * k / 11
        z = model.h(np.array([0.2, f, 0.3 * f])).reshape(4, 3)
        z = z + rng.normal(0.0, 2e-3, z.shape)
        cells = [f"{1.0 * k:.1f}"]
        for c in channel_order:
            for j in range(4):
                missing = (k == 5 and c == 1 and j == 2)          # one missing peak
                cells.append("" if missing else f"{z[j, c]:.4f}")
        cells.append("OK")
        lines.append(",".join(cells))
    (HERE / "peak_log.csv").write_text("\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
