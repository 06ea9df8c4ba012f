"""Reading the needle-parameter JSON files of python-needle-shape-sensing (files written
here in that public format): rod, stations, the compensation + calibration map against a
hand computation in that package's signal order, and files that contradict themselves."""

import json

import numpy as np
import pytest

import fbgfilter as fg
from fbgfilter.needle import NeedleFileError, read_needle_json

RNG = np.random.default_rng(0)
MATS3 = {loc: RNG.normal(0, 3, (2, 3)).tolist() for loc in ("65.0", "100.0", "135.0", "155.0")}
THREE_CHANNEL = {
    "serial number": "3CH-4AA-TEST", "length": 165.0, "diameter": 1.27, "Emod": 200000,
    "pratio": 0.29, "# channels": 3, "# active areas": 4,
    "Sensor Locations": {"1": 65.0, "2": 100.0, "3": 135.0, "4": 155.0},
    "Calibration Matrices": MATS3,
}
MATS_MCF = {loc: RNG.normal(0, 500, (2, 3)).tolist() for loc in ("190.0", "165.0", "130.0",
                                                                   "100.0")}
MCF = {
    "serial number": "MCF-4CH-4AA-TEST", "length": 200.0, "diameter": 1.27, "Emod": 83000,
    "pratio": 0.33, "# channels": 4, "# active areas": 4,
    "Sensor Locations": {"1": 190.0, "2": 165.0, "3": 130.0, "4": 100.0},
    "Calibration Matrices": MATS_MCF, "Central Core CH": 4,
}


def _write(tmp_path, doc, name="needle.json"):
    p = tmp_path / name
    p.write_text(json.dumps(doc, indent=4))
    return p


def _package_curvature(doc, signals, central_mode=False):
    """That package's processing, written out: signals channel-major (CH1|AA1, CH1|AA2,
    ...); per AA subtract the mean of its outer channels (or the centre core), drop the
    centre core, apply the AA's matrix. Returns {location: (κx, κy)}."""
    n_ch, n_aa = doc["# channels"], doc["# active areas"]
    cc = doc.get("Central Core CH")
    out = {}
    for aa in range(1, n_aa + 1):
        loc = doc["Sensor Locations"][str(aa)]
        sig = np.array([signals[(ch - 1) * n_aa + (aa - 1)] for ch in range(1, n_ch + 1)])
        outer = [ch for ch in range(1, n_ch + 1) if ch != cc]
        vals = np.array([sig[ch - 1] for ch in outer])
        vals = vals - (sig[cc - 1] if central_mode else vals.mean())
        out[loc] = np.array(doc["Calibration Matrices"][f"{loc:.1f}"]) @ vals
    return out


def _frame(doc, signals):
    """Our frame (M, C): rows by increasing location, columns channels."""
    n_ch, n_aa = doc["# channels"], doc["# active areas"]
    locs = [doc["Sensor Locations"][str(a)] for a in range(1, n_aa + 1)]
    order = np.argsort(locs)
    per_aa = np.array(signals).reshape(n_ch, n_aa).T
    return per_aa[order], np.sort(locs)


def test_three_channel_needle(tmp_path):
    s = read_needle_json(_write(tmp_path, THREE_CHANNEL), noise_pm=1.0)
    assert isinstance(s, fg.Sensor) and s.level == "wavelength" and s.frame_shape == (4, 3)
    assert s.rod.length == pytest.approx(0.165) and s.rod.diameter == pytest.approx(1.27e-3)
    assert s.rod.youngs_modulus == pytest.approx(200e9)
    assert s.rod.poisson_ratio == pytest.approx(0.29)
    np.testing.assert_allclose(s.stations, [0.065, 0.100, 0.135, 0.155])
    shifts = RNG.normal(0, 0.05, 12)             # nm, no reference in the file: shifts
    frame, locs = _frame(THREE_CHANNEL, shifts)
    u = s.model_measurements(frame).reshape(4, 2)
    ref = _package_curvature(THREE_CHANNEL, shifts)
    for j, loc in enumerate(locs):
        np.testing.assert_allclose(u[j], ref[loc], rtol=1e-12, atol=1e-12)
    # the compensation rejects a common shift (temperature) exactly
    common = s.model_measurements(frame + 0.3)
    np.testing.assert_allclose(common, u.reshape(-1), atol=1e-12)


def test_multicore_needle_with_a_centre_core(tmp_path):
    path = _write(tmp_path, MCF)
    s = read_needle_json(path, noise_pm=0.5)
    np.testing.assert_allclose(s.stations, [0.100, 0.130, 0.165, 0.190])
    assert s.rod.youngs_modulus == pytest.approx(83e9)
    signals = RNG.normal(0, 0.05, 16)
    frame, locs = _frame(MCF, signals)
    for mode, central in (("mean", False), ("central", True)):
        sm = read_needle_json(path, noise_pm=0.5, compensation=mode)
        u = sm.model_measurements(frame).reshape(4, 2)
        ref = _package_curvature(MCF, signals, central_mode=central)
        for j, loc in enumerate(locs):
            np.testing.assert_allclose(u[j], ref[loc], rtol=1e-12, atol=1e-9)
    # the centre core does not enter the default (mean) map
    assert np.all(s.calibration.gain[:, :, 3] == 0)
    # the curvature covariance is the wavelength noise through that map
    G = s.calibration.gain[0]
    np.testing.assert_allclose(s.curvature_noise_cov()[0], G @ G.T * (0.5e-3) ** 2)


def test_reference_wavelengths_in_either_form(tmp_path):
    lam0 = 1530 + RNG.uniform(0, 30, 12)
    flat = dict(THREE_CHANNEL, **{"Reference Wavelengths": lam0.tolist()})
    keyed = dict(THREE_CHANNEL, **{"Reference Wavelengths": {
        f"{THREE_CHANNEL['Sensor Locations'][str(a)]:.1f}":
            [lam0[(c - 1) * 4 + (a - 1)] for c in (1, 2, 3)] for a in (1, 2, 3, 4)}})
    shifts = RNG.normal(0, 0.05, 12)
    expect = read_needle_json(_write(tmp_path, THREE_CHANNEL)).model_measurements(
        _frame(THREE_CHANNEL, shifts)[0])
    for doc in (flat, keyed):
        s = read_needle_json(_write(tmp_path, doc, "ref.json"))
        got = s.model_measurements(_frame(doc, lam0 + shifts)[0])
        np.testing.assert_allclose(got, expect, atol=1e-9)


def test_a_needle_without_calibration_is_a_curvature_sensor(tmp_path):
    doc = {k: v for k, v in THREE_CHANNEL.items() if k != "Calibration Matrices"}
    s = read_needle_json(_write(tmp_path, doc))
    assert s.level == "curvature" and s.n_stations == 4


@pytest.mark.parametrize("change,match", [
    (dict(length=90.0), r"contradicts itself: the needle is 90 mm long but its sensor "
                        r"locations lie at 65-155 mm"),
    ({"# active areas": 5}, "lists 4"),
    ({"Central Core CH": 7}, r"channel number in 1\.\.3"),
    ({"Calibration Matrices": {**MATS3, "65.0": [[1, 2], [3, 4]]}}, r"2 × 3"),
    ({"Calibration Matrices": {"65.0": MATS3["65.0"], "70.0": MATS3["100.0"]}},
     "matches no entry"),
    ({"Calibration Matrices": {"65.0": MATS3["65.0"]}}, r"no calibration matrix for the "
                                                        r"sensor location"),
    ({"Emod": -1}, "positive"),
    ({"Reference Wavelengths": [1550.0] * 5}, "12 values"),
])
def test_files_that_contradict_themselves_are_refused(tmp_path, change, match):
    with pytest.raises(NeedleFileError, match=match):
        read_needle_json(_write(tmp_path, {**THREE_CHANNEL, **change}))


def test_unreadable_files(tmp_path):
    bad = tmp_path / "bad.json"
    bad.write_text("{ not json")
    with pytest.raises(NeedleFileError, match="not valid JSON"):
        read_needle_json(bad)
    with pytest.raises(NeedleFileError, match="cannot read"):
        read_needle_json(tmp_path / "missing.json")
    with pytest.raises(NeedleFileError, match=r"missing key\(s\) \['Sensor Locations'\]"):
        read_needle_json(_write(tmp_path, {k: v for k, v in THREE_CHANNEL.items()
                                           if k != "Sensor Locations"}))
    with pytest.raises(ValueError, match="compensation='central' needs a centre core"):
        read_needle_json(_write(tmp_path, THREE_CHANNEL), compensation="central")
