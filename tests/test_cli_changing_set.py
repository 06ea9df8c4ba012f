"""The changing set of loads through the command line: ``estimate --loads auto`` (the
bank of Kalman filters of ``fg.track(..., loads="auto")``, and the per-frame choice of
the snapshot method), ``batch`` with ``[estimation] loads = "auto"``, ``live --loads
auto`` through a pipe, the run summaries, the goodness of fit in the estimates files and
one warning line per run."""

from __future__ import annotations

import io as stdio
import sys

import numpy as np
import pytest

import fbgfilter as fg
from fbgfilter import cli, io, live
from fbgfilter.estimators.snapshot import estimate_snapshot
from fbgfilter.scenarios import simulate_scenario

#: appear-disappear (a contact fades out at τ = 0.35, is absent, returns at τ = 0.6) over
#: 3 s: 150 frames at 50 Hz
FRAMES, RATE = 150, 50.0


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    folder = tmp_path_factory.mktemp("changing")
    rec = folder / "ad.csv"
    assert cli.main(["simulate", "appear-disappear", "--out", str(rec), "--frames",
                     str(FRAMES), "--rate", str(RATE), "--seed", "2"]) == 0
    return rec, rec.with_suffix(".toml")


@pytest.fixture(scope="module")
def ekf_auto(recording, tmp_path_factory):
    """``estimate --method ekf --loads auto`` with every other default, and its stdout."""
    rec, cfg = recording
    out = tmp_path_factory.mktemp("est") / "ad_ekf.csv"
    buf = stdio.StringIO()
    old, sys.stdout = sys.stdout, buf
    try:
        assert cli.main(["estimate", str(rec), "--config", str(cfg), "--method", "ekf",
                         "--loads", "auto", "--out", str(out)]) == 0
    finally:
        sys.stdout = old
    return out, buf.getvalue()


def _true_count(data) -> np.ndarray:
    """Loads present in the truth: the contact's force is exactly 0 while it is absent."""
    return (np.hypot(data.truth[:, 1], data.truth[:, 2]) > 0).astype(int)


def _far_from_changes(times, count, margin: float = 0.3) -> np.ndarray:
    changes = times[np.flatnonzero(np.diff(count)) + 1]
    return np.all(np.abs(times[:, None] - changes[None, :]) > margin, axis=1)


def test_estimate_loads_auto_is_track_loads_auto(recording, ekf_auto):
    """The estimates written are fg.track(..., loads="auto") of the recording (padded,
    n_loads and p_<spec> columns), and the count is right away from the changes."""
    rec, cfg = recording
    out, printed = ekf_auto
    data, config = io.read_recording(rec), io.load_config(cfg)
    ref = fg.track(config.sensor("curvature"), data.times, data.data, loads="auto",
                   method="ekf")
    got = io.read_estimates(out)
    assert got.hypothesis_specs == ref.hypothesis_specs == ("none", "point:1", "point:2")
    np.testing.assert_array_equal(got.present, ref.present)
    np.testing.assert_allclose(got.mean, ref.mean, rtol=1e-9, atol=1e-15)
    np.testing.assert_allclose(got.hypothesis_probabilities, ref.hypothesis_probabilities,
                               rtol=1e-9, atol=1e-12)
    # the CSV's count and probability columns are the series'
    with open(out, encoding="utf-8") as fh:
        fh.readline()
        header = fh.readline().strip().split(",")
    table = np.loadtxt(out, delimiter=",", skiprows=2)
    np.testing.assert_array_equal(table[:, header.index("n_loads")], ref.n_loads)
    np.testing.assert_allclose(table[:, header.index("p_point:1")],
                               ref.hypothesis_probabilities[:, 1], rtol=1e-12)
    # present loads have finite intervals, absent ones none
    lo = table[:, header.index("load0_magnitude_lo95")]
    assert np.all(np.isfinite(lo[ref.n_loads >= 1])) and np.all(np.isnan(lo[ref.n_loads == 0]))
    # the count: right in every one of the 92 frames farther than 0.3 s from a change
    truth = _true_count(data)
    far = _far_from_changes(data.times, truth)
    assert far.sum() == 92
    assert np.mean(got.n_loads[far] == truth[far]) >= 0.95
    # one summary line: the hypotheses and the share of the frames per count
    line = next(ln for ln in printed.splitlines() if ln.startswith("loads auto:"))
    assert "hypotheses none, point:1, point:2" in line and "1 load " in line
    share = 100 * np.mean(got.n_loads[~got.rejected] == 1)
    assert f"1 load {share:.1f} %" in line
    assert "ekf: 150 frames, loads auto (up to point:2)" in printed


def test_estimate_loads_auto_accuracy_of_the_present_load(recording, ekf_auto):
    """Where one load is present (truth and estimate), it is the simulated one: force
    within 2 % of the largest force, location within 2 mm (RMS)."""
    rec, _ = recording
    data = io.read_recording(rec)
    got = io.read_estimates(ekf_auto[0])
    truth = _true_count(data)
    one = (truth == 1) & (got.n_loads == 1) & _far_from_changes(data.times, truth)
    force = np.hypot(data.truth[:, 1], data.truth[:, 2])
    f_rmse = np.sqrt(np.mean((got.magnitudes[one, 0] - force[one]) ** 2))
    s_rmse = np.sqrt(np.mean((got.locations[one, 0] - data.truth[one, 0]) ** 2))
    assert f_rmse <= 0.02 * force.max()
    assert s_rmse <= 2e-3


def test_goodness_of_fit_round_trips_through_the_estimates_files(ekf_auto):
    """series.fit is written to the NPZ (every field) and to the CSV's comment line, and
    read back."""
    out, printed = ekf_auto
    got = io.read_estimates(out)
    fit = got.fit
    assert isinstance(fit, fg.GoodnessOfFit) and fit.dof > 0 and fit.frames > 100
    with open(out, encoding="utf-8") as fh:
        comment = fh.readline()
    assert comment.startswith("# fbgfilter estimates")
    cells = dict(c.split("=") for c in comment.split("; fit ")[1].split())
    assert float(cells["chi2"]) == fit.chi2 and int(cells["dof"]) == fit.dof
    assert float(cells["p_value"]) == fit.p_value
    assert int(cells["implausible_frames"]) == fit.implausible_frames
    assert f"fit χ²/dof {fit.reduced_chi2:.3g}" in printed


def test_goodness_of_fit_round_trip_exact(tmp_path):
    """Every field of a GoodnessOfFit survives write_estimates / read_estimates; a
    series without one reads back without one."""
    lm = fg.LoadModel.from_spec("point:1", 0.2)
    T = 4
    mean = np.tile([0.1, 0.2, -0.05], (T, 1))
    cov = np.tile(np.diag([1e-6, 1e-4, 1e-4]), (T, 1, 1))
    fit = fg.GoodnessOfFit(chi2=123.456789012345, dof=117, p_value=0.3333333333333,
                           converged=False, frames=4, implausible_frames=2,
                           nonconverged_frames=1, beyond_elastic=3, scale=1.25,
                           gated_frames=1)
    series = fg.EstimateSeries(np.arange(T) * 0.01, mean, cov, lm.names, lm, fit=fit)
    io.write_estimates(tmp_path / "e.csv", series)
    assert io.read_estimates(tmp_path / "e.csv").fit == fit
    bare = fg.EstimateSeries(np.arange(T) * 0.01, mean, cov, lm.names, lm)
    io.write_estimates(tmp_path / "b.csv", bare)
    assert io.read_estimates(tmp_path / "b.csv").fit is None
    assert "; fit" not in (tmp_path / "b.csv").read_text().splitlines()[0]


def test_estimate_snapshot_loads_auto_chooses_per_frame(recording, tmp_path, capsys):
    """snapshot --loads auto: each frame's own most probable hypothesis (the
    estimate_snapshot(..., "auto") of that frame), in the changing set's layout."""
    rec, cfg = recording
    data, config = io.read_recording(rec), io.load_config(cfg)
    short = tmp_path / "short.csv"
    keep = np.r_[40:60]   # the contact fades out (τ = 0.30-0.35) and is absent
    io.write_recording(short, data.times[keep], curvature=data.data[keep])
    out, tip = tmp_path / "snap.csv", tmp_path / "tip.csv"
    assert cli.main(["estimate", str(short), "--config", str(cfg), "--method", "snapshot",
                     "--loads", "auto", "--out", str(out), "--tip-track", str(tip)]) == 0
    printed = capsys.readouterr().out
    assert "loads auto: hypotheses none, point:1, point:2" in printed
    assert "without a shape" not in printed
    got = io.read_estimates(out)
    assert got.hypothesis_specs == ("none", "point:1", "point:2")
    assert set(got.n_loads) == {0, 1}   # both counts occur in these frames
    sensor = config.sensor("curvature")
    for k in (0, 19):   # cold-started reference fits of a present and an absent load
        ref = estimate_snapshot(sensor, data.data[keep[k]], "auto",
                                hypotheses=("none", "point:1", "point:2"), axial=False)
        assert got.n_loads[k] == ref.load_model.n_loads
        n = ref.load_model.n_params
        np.testing.assert_allclose(got.mean[k, :n], ref.mean, rtol=1e-4, atol=1e-7)
        probs = {h.spec: h.probability for h in ref.diagnostics["hypotheses"]}
        np.testing.assert_allclose(got.hypothesis_probabilities[k],
                                   [probs.get(h, 0.0) for h in got.hypothesis_specs],
                                   atol=1e-3)
    assert np.all(np.isnan(got.mean[got.n_loads == 0, :3]))   # absent: no location
    # the tip track of a frame is the shape of that frame's own estimate (its present
    # loads only): a frame of each count
    with open(tip, encoding="utf-8") as fh:
        fh.readline()
        header = fh.readline().strip().split(",")
    table = np.loadtxt(tip, delimiter=",", skiprows=2)
    col = {name: table[:, i] for i, name in enumerate(header)}
    assert np.all(col["valid"] == 1)
    for k in (int(np.argmax(got.n_loads == 1)), int(np.argmax(got.n_loads == 0))):
        own = fg.shape(sensor, got[k], [sensor.rod.length])
        xyz = [col["tip_x"][k], col["tip_y"][k], col["tip_z"][k]]
        np.testing.assert_allclose(xyz, own.positions[0], rtol=1e-9, atol=1e-12)
        std = [col["tip_x_std"][k], col["tip_y_std"][k], col["tip_z_std"][k]]
        np.testing.assert_allclose(std, np.sqrt(np.diag(own.cov[0])), rtol=1e-6,
                                   atol=1e-12)


def test_batch_with_loads_auto_in_the_configuration_is_estimate(recording, ekf_auto,
                                                               tmp_path, capsys):
    """[estimation] loads = "auto" in the configuration, through batch (serial): the
    same estimates as estimate --loads auto."""
    rec, cfg = recording
    auto_cfg = tmp_path / "auto.toml"
    text = cfg.read_text()
    assert 'loads = "point:1"' in text
    auto_cfg.write_text(text.replace('loads = "point:1"', 'loads = "auto"'))
    assert io.load_config(auto_cfg).loads == "auto"
    out = tmp_path / "batch"
    assert cli.main(["batch", str(rec), "--config", str(auto_cfg), "--method", "ekf",
                     "--out", str(out), "--workers", "0", "--quiet"]) == 0
    got = io.read_estimates(out / "ad_ekf.csv")
    ref = io.read_estimates(ekf_auto[0])
    np.testing.assert_array_equal(got.mean, ref.mean)
    np.testing.assert_array_equal(got.present, ref.present)


def test_one_warning_line_for_a_track_that_misfits_and_reacquires(tmp_path, capsys):
    """Two loads tracked as one: the misfit and the re-acquisitions in one line."""
    rec = tmp_path / "two.csv"
    assert cli.main(["simulate", "two-point", "--out", str(rec), "--frames", "60",
                     "--seed", "3"]) == 0
    capsys.readouterr()
    assert cli.main(["estimate", str(rec), "--config", str(rec.with_suffix(".toml")),
                     "--method", "ekf", "--loads", "point:1", "--process", "random_walk",
                     "--process-noise", "rod", "--out", str(tmp_path / "e.csv"),
                     "--quiet"]) == 0
    warned = [ln for ln in capsys.readouterr().err.splitlines() if "warning:" in ln]
    assert len(warned) == 1
    assert "does not fit" in warned[0] and "re-acquired from a snapshot in" in warned[0]


# --------------------------------------------------------------------------- live
@pytest.fixture(scope="module")
def stream():
    sim = simulate_scenario("appear-disappear", rng=np.random.default_rng(4), frames=120,
                            rate=100.0)
    M = sim.stations.size
    header = ",".join(["t"] + [f"u{c + 1}_{j}" for j in range(M) for c in range(2)])
    rows = [",".join([repr(float(t))] + [repr(float(v)) for v in z])
            for t, z in zip(sim.times, sim.measurements)]
    return sim, [header] + rows


@pytest.fixture(scope="module")
def live_config(stream, tmp_path_factory):
    sim, _ = stream
    path = tmp_path_factory.mktemp("live") / "live.toml"
    io.write_config(io.Config(rod=sim.rod, fiber=fg.MulticoreFiber(sim.stations),
                              noise_std=sim.noise, loads="auto", method="ekf"), path)
    return path


def test_live_loads_auto_through_a_pipe(stream, live_config, monkeypatch, capsys):
    """live with the configuration's loads = "auto": the bank steps online; each row is
    the padded estimate of the most probable hypothesis in the estimates CSV's columns,
    equal to the offline bank's filtered run; one summary line on stderr."""
    sim, lines = stream
    monkeypatch.setattr(sys, "stdin", stdio.StringIO("\n".join(lines) + "\n"))
    assert cli.main(["live", "--config", str(live_config), "--timescale", "0.3"]) == 0
    captured = capsys.readouterr()
    rows = [ln for ln in captured.out.splitlines() if ln]
    columns = rows[0].split(",")
    values = np.array([[float(c) for c in ln.split(",")] for ln in rows[1:]])
    assert values.shape[0] == 120
    est = live.LiveEstimator(sim.sensor, "ekf", loads="auto", timescale=0.3)
    assert columns == est.columns
    assert columns[-5:] == ["n_loads", "p_none", "p_point:1", "p_point:2", "nis",
                            "rejected"][-5:]
    ref = est.offline_tracker(sim.times[:1], sim.measurements[:1]).run(sim.times,
                                                                       sim.measurements)
    means = values[:, [columns.index(n) for n in ref.names]]
    np.testing.assert_allclose(means, ref.mean, rtol=1e-12, atol=1e-15)
    np.testing.assert_array_equal(values[:, columns.index("n_loads")], ref.n_loads)
    np.testing.assert_allclose(values[:, columns.index("p_point:1")],
                               ref.hypothesis_probabilities[:, 1], rtol=1e-9, atol=1e-12)
    # the absent contact is seen: 0 loads in the middle, 1 at both ends
    n = values[:, columns.index("n_loads")]
    assert n[:30].max() == 1 and n[50:70].max() == 0 and n[-20:].min() == 1
    err = captured.err.splitlines()
    assert len(err) == 1
    assert err[0].startswith("fbgfilter live: 120 frames, 0 lines skipped, 120 estimates")
    assert "frames/s" in err[0] and "rejected" in err[0] and "fit χ²/dof" in err[0]


def test_live_summary_says_the_misfit(stream, tmp_path, monkeypatch, capsys):
    """A noise level 4x too small: the summary line carries the misfit message (no
    separate warning line)."""
    sim, lines = stream
    cfg = tmp_path / "small_noise.toml"
    io.write_config(io.Config(rod=sim.rod, fiber=fg.MulticoreFiber(sim.stations),
                              noise_std=sim.noise / 4, loads="point:1", method="ekf"), cfg)
    monkeypatch.setattr(sys, "stdin", stdio.StringIO("\n".join(lines[:41]) + "\n"))
    assert cli.main(["live", "--config", str(cfg), "--warmup", "0"]) == 0
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 1
    assert err[0].startswith("fbgfilter live: 40 frames")
    assert "misfit: the load model does not fit" in err[0]
