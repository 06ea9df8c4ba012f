"""Many recordings: in process, a local pool and a real Dask cluster on loopback give the
serial run's estimates to the last digit; a failing recording is reported, the others
finish. Also `fbgfilter batch` and `--process-from` through the CLI."""

import os
import socket
import subprocess
import sys
import time

import numpy as np
import pytest

from fbgfilter import batch, cli, io


@pytest.fixture(scope="module")
def recordings(tmp_path_factory):
    d = tmp_path_factory.mktemp("batch")
    paths = []
    for i in range(3):
        rec = d / f"rec{i}.csv"
        assert cli.main(["simulate", "moving-contact", "--frames", "60", "--seed", str(i),
                         "--out", str(rec)]) == 0
        paths.append(rec)
    return paths, paths[0].with_suffix(".toml")


@pytest.fixture(scope="module")
def serial(recordings, tmp_path_factory):
    recs, cfg = recordings
    out = tmp_path_factory.mktemp("serial")
    return cli.batch_estimate(recs, cfg, out, batch.BatchOptions(method="ekf"), workers=0)


def _same(a, b):
    for x, y in zip(a, b):
        assert x.ok and y.ok, (x.error, y.error)
        ea, eb = io.read_estimates(x.estimates), io.read_estimates(y.estimates)
        np.testing.assert_array_equal(ea.mean, eb.mean)
        np.testing.assert_array_equal(ea.cov, eb.cov)


def test_serial_batch_equals_one_estimate_per_recording(recordings, serial, tmp_path):
    recs, cfg = recordings
    assert [it.recording for it in serial] == [str(r.resolve()) for r in recs]
    out = tmp_path / "one.csv"
    assert cli.main(["estimate", str(recs[1]), "--config", str(cfg), "--method", "ekf",
                     "--out", str(out), "--quiet"]) == 0
    one = io.read_estimates(out)
    got = io.read_estimates(serial[1].estimates)
    np.testing.assert_allclose(got.mean, one.mean, rtol=1e-12, atol=1e-15)
    summary = (serial[0].estimates and
               (os.path.dirname(serial[0].estimates) + os.sep + batch.SUMMARY_NAME))
    rows = open(summary).read().splitlines()
    assert rows[0].startswith("recording,estimates,method,frames") and len(rows) == 4
    assert all(np.isfinite(it.force_rmse) and 0 < it.coverage <= 1 for it in serial)


def test_local_pool_gives_the_serial_numbers(recordings, serial, tmp_path):
    recs, cfg = recordings
    pooled = cli.batch_estimate(recs, cfg, tmp_path, batch.BatchOptions(method="ekf"),
                             workers=2)
    _same(serial, pooled)


def test_a_warm_pool_serves_several_batches_with_the_serial_numbers(recordings, serial,
                                                                    tmp_path):
    """A WorkerPool is started and warmed once (every process answers before any
    recording is sent) and then serves two batches; the recordings are dispatched the
    largest first, the items come back in the order given, with the serial numbers."""
    recs, cfg = recordings
    big = tmp_path / "big.csv"          # a longer recording, listed last
    assert cli.main(["simulate", "moving-contact", "--frames", "120", "--seed", "7",
                     "--out", str(big)]) == 0
    with batch.WorkerPool(2) as pool:
        assert len(pool.pids) == 2 and os.getpid() not in pool.pids
        first = cli.batch_estimate(recs, cfg, tmp_path / "a", batch.BatchOptions(method="ekf"),
                                   pool=pool)
        done = []
        second = cli.batch_estimate(list(recs) + [big], cfg, tmp_path / "b",
                                    batch.BatchOptions(method="ekf"), pool=pool,
                                    on_done=done.append)
    _same(first, serial)
    _same(second[:3], serial)
    assert [it.recording for it in second] == [str(r.resolve()) for r in recs + [big]]
    assert second[3].ok and second[3].frames == 120 and len(done) == 4
    with pytest.raises(ValueError, match="not several"):
        cli.batch_estimate(recs, cfg, tmp_path / "c", pool=pool, workers=2)
    with pytest.raises(ValueError, match="positive integer"):
        batch.WorkerPool(0)


def test_a_failing_recording_is_reported_and_the_others_finish(recordings, tmp_path):
    recs, cfg = recordings
    bad = tmp_path / "broken.csv"
    bad.write_text("t,u1_0\n0.0,not-a-number\n")
    items = cli.batch_estimate([recs[0], bad], cfg, tmp_path / "out",
                            batch.BatchOptions(method="ekf"), workers=0)
    assert items[0].ok and not items[1].ok
    assert "broken.csv" in items[1].error and "\n" not in items[1].error
    with pytest.raises(ValueError, match="same name"):
        cli.batch_estimate([recs[0], recs[0]], cfg, tmp_path / "dup", workers=0)


def _free_port() -> int:
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


def test_dask_cluster_on_loopback_gives_the_serial_numbers(recordings, serial, tmp_path):
    pytest.importorskip("distributed")
    recs, cfg = recordings
    port = _free_port()
    address = f"tcp://127.0.0.1:{port}"
    env = dict(os.environ, OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1")
    quiet = dict(stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env)
    scheduler = subprocess.Popen([sys.executable, "-m", "distributed.cli.dask_scheduler",
                                  "--host", "127.0.0.1", "--port", str(port),
                                  "--no-dashboard"], **quiet)
    workers = subprocess.Popen([sys.executable, "-m", "distributed.cli.dask_worker", address,
                                "--nworkers", "2", "--nthreads", "1", "--no-dashboard",
                                "--host", "127.0.0.1"], **quiet)
    try:
        deadline = time.monotonic() + 60
        items = None
        while items is None:
            try:
                items = cli.batch_estimate(recs, cfg, tmp_path,
                                           batch.BatchOptions(method="ekf"),
                                           scheduler=address)
            except ConnectionError:
                if time.monotonic() > deadline:
                    raise
                time.sleep(1.0)
        _same(serial, items)
    finally:
        for proc in (workers, scheduler):
            proc.terminate()
        for proc in (workers, scheduler):
            try:
                proc.wait(timeout=20)
            except subprocess.TimeoutExpired:
                proc.kill()


def test_bad_batch_arguments(recordings, tmp_path):
    recs, cfg = recordings
    with pytest.raises(ValueError, match="no recordings"):
        cli.batch_estimate([], cfg, tmp_path)
    with pytest.raises(ValueError, match="not both"):
        cli.batch_estimate(recs, cfg, tmp_path, workers=2, scheduler="tcp://127.0.0.1:1")
    with pytest.raises(ConnectionError, match="cannot reach the Dask scheduler"):
        cli.batch_estimate(recs, cfg, tmp_path, scheduler=f"tcp://127.0.0.1:{_free_port()}")


# --------------------------------------------------------------------------- the CLI
def test_batch_writes_every_recording_and_a_summary(recordings, tmp_path, capsys):
    paths, cfg = recordings
    out = tmp_path / "b"
    assert cli.main(["batch", *map(str, paths), "--config", str(cfg), "--method", "ekf",
                     "--out", str(out), "--workers", "0", "--quiet"]) == 0
    text = capsys.readouterr().out
    assert f"{len(paths)} of {len(paths)} recordings" in text and "created folder" in text
    for p in paths:
        est = io.read_estimates(out / f"{p.stem}_ekf.csv")
        ref = tmp_path / f"{p.stem}.csv"
        assert cli.main(["estimate", str(p), "--config", str(cfg), "--method", "ekf",
                         "--out", str(ref), "--quiet"]) == 0
        np.testing.assert_allclose(est.mean, io.read_estimates(ref).mean, rtol=1e-12,
                                   atol=1e-15)
    assert (out / "batch_summary.csv").read_text().count("\n") == len(paths) + 1


def test_batch_reports_a_failing_recording_and_exits_1(recordings, tmp_path, capsys):
    paths, cfg = recordings
    assert cli.main(["batch", str(paths[0]), str(tmp_path / "missing.csv"), "--config",
                     str(cfg), "--method", "ekf", "--out", str(tmp_path / "c"),
                     "--workers", "0", "--quiet"]) == 1
    cap = capsys.readouterr()
    assert "missing.csv" in cap.out and "failed:" in cap.out
    assert cap.err.strip().splitlines() == [
        "fbgfilter: 1 of 2 recordings failed (see the summary); the others were written"]


def test_process_from_reuses_a_tuned_process(recordings, tmp_path, capsys):
    paths, cfg = recordings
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


def test_live_starts_tuned_from_a_saved_process(recordings, tmp_path):
    import fbgfilter as fg
    from fbgfilter.live import LiveEstimator
    from fbgfilter.scenarios import simulate_scenario

    paths, cfg = recordings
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
