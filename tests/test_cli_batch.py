"""`fbgfilter batch` and `--process-from` through the CLI."""

import numpy as np
import pytest

from fbgfilter import cli, io


@pytest.fixture(scope="module")
def recs(tmp_path_factory):
    d = tmp_path_factory.mktemp("clibatch")
    out = []
    for i in range(2):
        r = d / f"r{i}.csv"
        assert cli.main(["simulate", "moving-contact", "--frames", "60", "--seed", str(i),
                         "--out", str(r)]) == 0
        out.append(r)
    return out, out[0].with_suffix(".toml")


def test_batch_writes_every_recording_and_a_summary(recs, tmp_path, capsys):
    paths, cfg = recs
    out = tmp_path / "b"
    assert cli.main(["batch", *map(str, paths), "--config", str(cfg), "--method", "ekf",
                     "--out", str(out), "--workers", "0", "--quiet"]) == 0
    text = capsys.readouterr().out
    assert "2 of 2 recordings" in text and "created folder" in text
    for p in paths:
        est = io.read_estimates(out / f"{p.stem}_ekf.csv")
        ref = tmp_path / f"{p.stem}.csv"
        assert cli.main(["estimate", str(p), "--config", str(cfg), "--method", "ekf",
                         "--out", str(ref), "--quiet"]) == 0
        np.testing.assert_allclose(est.mean, io.read_estimates(ref).mean, rtol=1e-12,
                                   atol=1e-15)
    assert (out / "batch_summary.csv").read_text().count("\n") == 3


def test_batch_reports_a_failing_recording_and_exits_1(recs, tmp_path, capsys):
    paths, cfg = recs
    assert cli.main(["batch", str(paths[0]), str(tmp_path / "missing.csv"), "--config",
                     str(cfg), "--method", "ekf", "--out", str(tmp_path / "c"),
                     "--workers", "0", "--quiet"]) == 1
    cap = capsys.readouterr()
    assert "missing.csv" in cap.out and "failed:" in cap.out
    assert cap.err.strip().splitlines() == [
        "fbgfilter: 1 of 2 recordings failed (see the summary); the others were written"]


def test_process_from_reuses_a_tuned_process(recs, tmp_path, capsys):
    paths, cfg = recs
    first = tmp_path / "first.csv"
    assert cli.main(["estimate", str(paths[0]), "--config", str(cfg), "--method", "ukf",
                     "--out", str(first), "--quiet"]) == 0
    tuned = io.read_estimates(first).process
    second = tmp_path / "second.csv"
    capsys.readouterr()
    assert cli.main(["estimate", str(paths[1]), "--config", str(cfg), "--method", "ekf",
                     "--process-from", str(first), "--out", str(second), "--quiet"]) == 0
    assert f"process {tuned.kind} from {first} (not tuned)" in capsys.readouterr().out
    got = io.read_estimates(second).process
    np.testing.assert_array_equal(got.spectral_density, tuned.spectral_density)
    # --process-from takes the place of the tuning options: both is an error
    assert cli.main(["estimate", str(paths[1]), "--config", str(cfg), "--process-from",
                     str(first), "--tune-frames", "50", "--out", str(second)]) == 1
    assert "--process-from takes the place of --tune-frames" in capsys.readouterr().err
    # tuned for other loads
    assert cli.main(["estimate", str(paths[1]), "--config", str(cfg), "--loads", "point:2",
                     "--process-from", str(first), "--out", str(second)]) == 1
    assert "tuned for loads point:1" in capsys.readouterr().err


def test_live_starts_tuned_from_a_saved_process(recs, tmp_path):
    import fbgfilter as fg
    from fbgfilter.live import LiveEstimator
    from fbgfilter.scenarios import simulate_scenario

    paths, cfg = recs
    first = tmp_path / "first.csv"
    assert cli.main(["estimate", str(paths[0]), "--config", str(cfg), "--method", "ekf",
                     "--out", str(first), "--quiet"]) == 0
    sim = simulate_scenario("moving-contact", rng=np.random.default_rng(3), frames=20)
    proc = fg.read_process(first, sensor=sim.sensor, loads=sim.load_model)
    live = LiveEstimator(sim.sensor, "ekf", loads=sim.load_model, process=proc)
    out = [live.step(t, z) for t, z in zip(sim.times, sim.measurements)]
    assert all(len(o) == 1 for o in out)  # no frame held back: it starts tuned
    with pytest.raises(ValueError, match="warmup must be 0"):
        LiveEstimator(sim.sensor, "ekf", loads=sim.load_model, process=proc, warmup=50)
