"""Live estimation: parsing a frame stream, the online estimator, sockets, ``fbgfilter live``.

The reference for every live output is the offline run (``tracker.run``) of the same
tracker on the same data (:meth:`LiveEstimator.offline_tracker`); the estimate lines must
have the columns and values of the estimates CSV written by ``fbgfilter.io``. Sockets are
bound to 127.0.0.1 only, and every wait has a timeout.
"""

from __future__ import annotations

import io as stdio
import os
import shutil
import socket
import subprocess
import sys
import sysconfig
import threading
import time
from pathlib import Path

import numpy as np
import pytest

import fbgfilter as fg
from fbgfilter import cli, io, live
from fbgfilter.scenarios import simulate_scenario

LOOPBACK = "127.0.0.1"


@pytest.fixture(scope="module")
def sim():
    return simulate_scenario("moving-contact", rng=np.random.default_rng(11), frames=80,
                             rate=100.0)


@pytest.fixture(scope="module")
def sensor(sim):
    return sim.sensor  # rod, stations and noise_std of the simulation


def _header(M: int) -> str:
    return ",".join(["t"] + [f"u{c + 1}_{j}" for j in range(M) for c in range(2)])


def _lines(sim) -> list[str]:
    rows = [",".join([repr(float(t))] + [repr(float(v)) for v in z])
            for t, z in zip(sim.times, sim.measurements)]
    return [_header(sim.stations.size)] + rows


def _parse_output(text: str) -> tuple[list[str], np.ndarray]:
    lines = [ln for ln in text.splitlines() if ln]
    return lines[0].split(","), np.array([[float(c) for c in ln.split(",")]
                                          for ln in lines[1:]])


def _state_means(columns: list[str], rows: np.ndarray, names) -> np.ndarray:
    return rows[:, [columns.index(n) for n in names]]


# =========================================================================== parsing
def test_frame_format_reads_any_column_order():
    header = "true_p0.s, U2_1 ,t,u1_0,extra,u2_0,u1_1"
    fmt = live.FrameFormat.from_header(header, n_stations=2)
    assert fmt.kind == "curvature" and fmt.n_columns == 7 and fmt.time_column == 2
    t, z = fmt.parse("0.13,4.0,0.5,1.0,junk,2.0,3.0\n")
    assert t == 0.5
    np.testing.assert_array_equal(z, [1.0, 2.0, 3.0, 4.0])  # u1_0, u2_0, u1_1, u2_1
    _, z = fmt.parse("0,, 0.6,1.0,x,nan,3.0")
    assert np.isnan(z[1]) and np.isnan(z[3]) and z[2] == 3.0
    wl = live.FrameFormat.from_header(["t", "wl_0_1", "wl_0_0"], n_stations=1, n_cores=2)
    assert wl.kind == "wavelength"
    np.testing.assert_array_equal(wl.parse("1.0,1550.2,1550.1")[1], [1550.1, 1550.2])
    semi = live.FrameFormat.from_header("t;u1_0;u2_0", n_stations=1)
    assert semi.parse("1;2;3")[0] == 1.0


@pytest.mark.parametrize("header, fragment", [
    ("u1_0,u2_0", "no time column"),
    ("t,a,b", "no measurement columns"),
    ("t,u1_0,u2_0,wl_0_0", "both curvature"),
    ("t,u1_0", "missing u2_0"),
    ("t,u1_0,u2_0,u1_1,u2_1", "unexpected u1_1, u2_1"),
    ("t,u1_0,U1_0,u2_0", "duplicate column"),
])
def test_frame_format_bad_header(header, fragment):
    with pytest.raises(live.FrameError, match=fragment):
        live.FrameFormat.from_header(header, n_stations=1)


def test_header_level():
    assert live.header_level("t,u1_0,u2_0,true_p0.s") == "curvature"
    assert live.header_level(["time", "WL_0_1", "wl_0_0"]) == "wavelength"
    assert live.header_level("t;u2_3;u1_3") == "curvature"  # fit to a config: from_header
    for header, fragment in [("t,a,b", "no measurement columns"),
                             ("t,u1_0,wl_0_0", "both curvature"),
                             ("t,u1_0,u1_00", "same curvature component"),
                             ("t,wl_0_0,WL_0_0", "duplicate column 'WL_0_0'")]:
        with pytest.raises(live.FrameError, match=f"^header: .*{fragment}"):
            live.header_level(header)


@pytest.mark.parametrize("line, fragment", [
    ("1.0,2.0", "2 cells, expected 3"),
    ("x,1,2", "time 'x' is not a number"),
    ("inf,1,2", "time is not finite"),
    ("1.0,abc,2", "cell 2: 'abc' is not a number"),
    ("1.0,inf,2", "infinite value"),
])
def test_frame_format_bad_line(line, fragment):
    fmt = live.FrameFormat.from_header("t,u1_0,u2_0", n_stations=1)
    with pytest.raises(live.FrameError, match=fragment):
        fmt.parse(line)


def test_estimate_lines_are_the_estimates_csv(sim, sensor, tmp_path):
    """Header and values of the live lines equal what io.write_estimates writes."""
    est = live.LiveEstimator(sensor, "ekf", loads=sim.load_model, timescale=0.3)
    ests = [e for k in range(5) for e in est.step(sim.times[k], sim.measurements[k])]
    series = fg.EstimateSeries(sim.times[:5], [e.mean for e in ests], [e.cov for e in ests],
                               ests[0].names, sim.load_model,
                               nis=[e.diagnostics["nis"] for e in ests],
                               rejected=[e.diagnostics["rejected"] for e in ests])
    csv_path, _ = io.write_estimates(tmp_path / "e.csv", series)
    written = [ln for ln in csv_path.read_text().splitlines() if not ln.startswith("#")]
    assert written[0] == ",".join(est.columns)
    for line, e in zip(written[1:], ests):
        np.testing.assert_allclose([float(c) for c in live.format_estimate(e).split(",")],
                                   [float(c) for c in line.split(",")], rtol=1e-15,
                                   equal_nan=True)


# =========================================================================== streams
def test_stream_reports_bad_lines_and_matches_offline(sim, sensor):
    lines = _lines(sim)
    noisy = (["# a comment", "", lines[0]] + lines[1:30] + ["garbage"] + [lines[30]]
             + [lines[29]] + lines[31:])  # a malformed line and a repeated (stale) frame
    est = live.LiveEstimator(sensor, "ekf", loads=sim.load_model, timescale=0.3)
    out, err = stdio.StringIO(), stdio.StringIO()
    summary = live.run_stream(noisy, est, out, err)
    assert (summary.frames, summary.skipped, summary.estimates) == (80, 2, 80)
    messages = err.getvalue().splitlines()
    assert messages[0] == "fbgfilter: line 33: 1 cells, expected 41 (skipped)"
    assert messages[1].startswith("fbgfilter: line 35: time 0.28 s does not increase")
    columns, rows = _parse_output(out.getvalue())
    assert columns == est.columns and rows.shape[0] == 80
    ref = live.LiveEstimator(sensor, "ekf", loads=sim.load_model, timescale=0.3).offline_tracker(
        sim.times[:1], sim.measurements[:1]).run(sim.times, sim.measurements)
    np.testing.assert_array_equal(rows[:, 0], sim.times)
    np.testing.assert_allclose(_state_means(columns, rows, ref.names), ref.mean, rtol=1e-13)
    np.testing.assert_allclose(rows[:, columns.index("p0.s_std")], ref.std[:, 0], rtol=1e-13)


@pytest.mark.parametrize("method,loads", [("ekf", None), ("ukf", None), ("ekf", "auto")])
def test_warm_up_leaves_the_estimator_as_it_was(sim, sensor, method, loads):
    """warm_up (run by `fbgfilter live` before the first frame) estimates synthetic
    frames with a throwaway copy: the estimator still has no tracker and no record, and
    its estimates are those of an estimator that was not warmed."""
    kw = {"loads": sim.load_model if loads is None else loads, "timescale": 0.3}
    est = live.LiveEstimator(sensor, method, **kw)
    est.warm_up()
    assert est.tracker is None and est.fit is None and est.rejected_frames == 0
    cold = live.LiveEstimator(sensor, method, **kw)
    for t, z in zip(sim.times[:25], sim.measurements[:25]):
        for a, b in zip(est.step(t, z), cold.step(t, z)):
            np.testing.assert_array_equal(a.mean, b.mean)
            np.testing.assert_array_equal(a.cov, b.cov)


def test_warmup_holds_frames_then_matches_offline(sim, sensor):
    est = live.LiveEstimator(sensor, "ukf", loads=sim.load_model, warmup=20)
    counts = [len(est.step(t, z)) for t, z in zip(sim.times, sim.measurements)]
    assert counts[:19] == [0] * 19 and counts[19] == 20 and counts[20:] == [1] * 60
    ref = est.offline_tracker(sim.times[:20], sim.measurements[:20]).run(sim.times,
                                                                          sim.measurements)
    est2 = live.LiveEstimator(sensor, "ukf", loads=sim.load_model, warmup=20)
    got = [e.mean for t, z in zip(sim.times, sim.measurements) for e in est2.step(t, z)]
    np.testing.assert_allclose(np.array(got), ref.mean, rtol=1e-12)
    # the tuned process noise differs from the untuned rod-scale default
    assert not np.allclose(est.tracker.process.spectral_density,
                           live.LiveEstimator(sensor, "ukf", loads=sim.load_model, timescale=1.0).offline_tracker(
                               sim.times[:1], sim.measurements[:1]).process.spectral_density)


def test_estimator_waits_for_a_usable_frame(sim, sensor):
    est = live.LiveEstimator(sensor, "isam2", loads=sim.load_model, timescale=0.3)
    assert est.step(0.0, np.full(sensor.n_stations * 2, np.nan)) == []  # dropped: no prior yet
    out = est.step(0.01, sim.measurements[1])
    assert len(out) == 2 and out[0].diagnostics["rejected"]
    with pytest.raises(live.FrameError, match="3 measurement values, expected 40"):
        est.step(0.02, np.zeros(3))


def test_stream_bad_header_and_level(sim, sensor):
    est = live.LiveEstimator(sensor, "ekf", loads=sim.load_model)
    with pytest.raises(live.FrameError, match="line 1: header: missing"):
        live.run_stream(["t,u1_0,u2_0", "0,1,2"], est, stdio.StringIO(), stdio.StringIO())
    wl_header = ",".join(["t"] + [f"wl_{j}_{k}" for j in range(20) for k in range(4)])
    wl_sensor = fg.Sensor(sim.rod, fiber=fg.MulticoreFiber(sim.stations), noise_pm=1.0,
                          temperature=False)
    with pytest.raises(live.FrameError, match="wavelength columns .* but the estimator "
                                              "works at curvature level"):
        live.run_stream([wl_header], est, stdio.StringIO(), stdio.StringIO())
    wl_est = live.LiveEstimator(wl_sensor, "ekf", loads=sim.load_model)
    with pytest.raises(live.FrameError, match="a curvature stream, but the estimator works "
                                              "at wavelength level"):
        live.run_stream([_header(20)], wl_est, stdio.StringIO(), stdio.StringIO())


def test_stream_builds_the_estimator_for_the_header_level(sim, sensor):
    """Given a function of the level, run_stream calls it once with the level of the
    header (or frame_format) and its output equals a run with that estimator."""
    levels: list[str] = []

    def make(level):
        levels.append(level)
        return live.LiveEstimator(sensor, "ekf", loads=sim.load_model, timescale=0.3)

    out = stdio.StringIO()
    summary = live.run_stream(["# comment", ""] + _lines(sim)[:11], make, out,
                              stdio.StringIO())
    ref = stdio.StringIO()
    est = live.LiveEstimator(sensor, "ekf", loads=sim.load_model, timescale=0.3)
    live.run_stream(_lines(sim)[:11], est, ref, stdio.StringIO())
    assert levels == ["curvature"] and summary.estimates == 10
    assert out.getvalue() == ref.getvalue()
    fmt = live.FrameFormat.from_header(_header(20), n_stations=20)
    live.run_stream(_lines(sim)[1:3], make, stdio.StringIO(), stdio.StringIO(),
                    frame_format=fmt)
    assert levels == ["curvature"] * 2
    wl_header = ",".join(["t"] + [f"wl_{j}_{k}" for j in range(20) for k in range(4)])
    with pytest.raises(live.FrameError, match=r"line 2: header: wavelength columns .* but "
                                              "the estimator works at curvature level"):
        live.run_stream(["", wl_header], make, stdio.StringIO(), stdio.StringIO())
    assert levels[-1] == "wavelength"

    def refuse(level):
        raise live.FrameError(f"header: no {level}, please")

    with pytest.raises(live.FrameError, match="^line 1: header: no curvature, please$"):
        live.run_stream(_lines(sim)[:2], refuse, stdio.StringIO(), stdio.StringIO())


def test_stream_without_header(sim, sensor):
    est = live.LiveEstimator(sensor, "ekf", loads=sim.load_model)
    for estimator in (est, lambda level: est):
        with pytest.raises(live.FrameError, match="line 2: no header line: the stream "
                                                  "starts with a frame"):
            live.run_stream(["# no header", _lines(sim)[1]], estimator, stdio.StringIO(),
                            stdio.StringIO())
    # an empty stream: nothing to do, unless the level was to come from the header
    out = stdio.StringIO()
    assert live.run_stream(["# nothing"], est, out, stdio.StringIO()).frames == 0
    assert out.getvalue() == ",".join(est.columns) + "\n"
    with pytest.raises(live.FrameError, match="ended before its header line"):
        live.run_stream(["# nothing"], lambda level: est, stdio.StringIO(),
                        stdio.StringIO())


@pytest.mark.parametrize("kwargs, fragment", [
    (dict(method="smoother"), "online method"),
    (dict(method="ekf", warmup=2), "warmup must be 0 or an integer >= 3"),
    (dict(method="ekf", timescale=0.0), "timescale must be positive"),
    (dict(method="ekf", process="jerk"), "process must be"),
])
def test_estimator_bad_input(sensor, kwargs, fragment):
    with pytest.raises(ValueError, match=fragment):
        live.LiveEstimator(sensor, **kwargs)


# =========================================================================== sockets
def _serve(payload: bytes, *, close: bool = True, hold: float = 0.0):
    """A one-shot loopback server sending ``payload``; returns (port, thread)."""
    server = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    server.bind((LOOPBACK, 0))
    server.listen(1)
    server.settimeout(10.0)
    port = server.getsockname()[1]

    def run():
        try:
            conn, _ = server.accept()
        except OSError:
            return
        with conn:
            conn.sendall(payload)
            time.sleep(hold)
        server.close()

    th = threading.Thread(target=run, daemon=True)
    th.start()
    return port, th


def test_socket_lines_until_the_peer_closes():
    port, th = _serve(b"a\nb\r\nc\n")
    lines = list(live.socket_lines(live.connect(f"{LOOPBACK}:{port}", 5.0), 5.0))
    th.join(5.0)
    assert [ln.rstrip("\r") for ln in lines] == ["a", "b", "c"]


def test_socket_closed_mid_line_is_reported():
    port, th = _serve(b"a\npartial")
    got = []
    with pytest.raises(live.StreamError, match="closed in the middle of a line"):
        for ln in live.socket_lines(live.connect(f"{LOOPBACK}:{port}", 5.0), 5.0):
            got.append(ln)
    th.join(5.0)
    assert got == ["a"]


def test_silent_sender_times_out():
    port, th = _serve(b"a\n", hold=0.8)
    start = time.perf_counter()
    with pytest.raises(live.StreamError, match="no data for 0.3 s"):
        list(live.socket_lines(live.connect(f"{LOOPBACK}:{port}", 0.3), 0.3))
    assert time.perf_counter() - start < 1.5
    th.join(5.0)


def test_connect_refused_and_listen_timeout():
    s = socket.socket()
    s.bind((LOOPBACK, 0))
    port = s.getsockname()[1]
    s.close()
    with pytest.raises(live.StreamError, match=f"cannot connect to {LOOPBACK}:{port}"):
        live.connect(f"{LOOPBACK}:{port}", 1.0)
    with pytest.raises(live.StreamError, match="no connection on 127.0.0.1"):
        live.listen("0", timeout=0.2)
    with pytest.raises(ValueError, match="HOST:PORT"):
        live.connect("5000")
    with pytest.raises(ValueError, match="bad port"):
        live.listen("localhost:http")


def test_listen_accepts_one_connection():
    ports = []

    def client():
        for _ in range(100):
            if ports:
                break
            time.sleep(0.01)
        with socket.create_connection((LOOPBACK, ports[0]), timeout=5.0) as c:
            c.sendall(b"hello\n")

    th = threading.Thread(target=client, daemon=True)
    th.start()
    conn = live.listen(f"{LOOPBACK}:0", timeout=5.0,
                       on_listening=lambda host, port: ports.append(port))
    assert list(live.socket_lines(conn, 5.0)) == ["hello"]
    th.join(5.0)


# =========================================================================== the CLI
@pytest.fixture(scope="module")
def config_file(sim, tmp_path_factory):
    path = tmp_path_factory.mktemp("live") / "live.toml"
    io.write_config(io.Config(rod=sim.rod, fiber=fg.MulticoreFiber(sim.stations),
                              noise_std=sim.noise, loads="point:1", method="ekf"), path)
    return path


def test_cli_live_stdin(sim, sensor, config_file, monkeypatch, capsys):
    text = "\n".join(_lines(sim)[:41] + ["0.3,oops"] + _lines(sim)[41:]) + "\n"
    monkeypatch.setattr(sys, "stdin", stdio.StringIO(text))
    assert cli.main(["live", "--config", str(config_file), "--warmup", "0",
                     "--timescale", "0.3"]) == 0
    captured = capsys.readouterr()
    columns, rows = _parse_output(captured.out)
    assert rows.shape[0] == 80
    err = captured.err.splitlines()
    assert err[0] == "fbgfilter: line 42: 2 cells, expected 41 (skipped)"
    assert err[1].startswith("fbgfilter live: 80 frames, 1 lines skipped, 80 estimates")
    ref = live.LiveEstimator(sensor, "ekf", loads=sim.load_model, timescale=0.3).offline_tracker(
        sim.times[:1], sim.measurements[:1]).run(sim.times, sim.measurements)
    np.testing.assert_allclose(_state_means(columns, rows, ref.names), ref.mean, rtol=1e-13)


def test_cli_live_columns_without_header(sim, config_file, monkeypatch, capsys):
    rows = _lines(sim)[1:11]
    monkeypatch.setattr(sys, "stdin", stdio.StringIO("\n".join(rows) + "\n"))
    assert cli.main(["live", "--config", str(config_file), "--warmup", "0", "--quiet",
                     "--columns", _header(sim.stations.size)]) == 0
    captured = capsys.readouterr()
    assert captured.err == ""
    assert len(captured.out.splitlines()) == 11


@pytest.fixture(scope="module")
def wl_sim():
    return simulate_scenario("moving-contact", rng=np.random.default_rng(12), frames=12,
                             rate=100.0, level="wavelength")


@pytest.mark.parametrize("level", [[], ["--level", "wavelength"]])
def test_cli_live_level_from_a_wavelength_header(wl_sim, config_file, level, monkeypatch,
                                                 capsys):
    """Without --level a wl_*_* header selects the wavelength level (with dT); an
    explicit --level that agrees gives the same output."""
    s = wl_sim
    C = s.fiber.n_cores
    header = ",".join(["t"] + [f"wl_{j}_{k}" for j in range(s.stations.size)
                               for k in range(C)])
    rows = [",".join([repr(float(t))] + [repr(float(v)) for v in z])
            for t, z in zip(s.times, s.measurements)]
    monkeypatch.setattr(sys, "stdin", stdio.StringIO("\n".join([header] + rows) + "\n"))
    assert cli.main(["live", "--config", str(config_file), "--warmup", "0", "--quiet",
                     "--timescale", "0.3", *level]) == 0
    captured = capsys.readouterr()
    assert captured.err == ""
    columns, out = _parse_output(captured.out)
    config = io.load_config(config_file)
    wl_sensor = config.sensor("wavelength")
    assert wl_sensor.temperature  # the CLI's default: a dT state
    ref = live.LiveEstimator(wl_sensor, "ekf", loads=config.load_model, timescale=0.3
                             ).offline_tracker(s.times[:1], s.measurements[:1]).run(
        s.times, s.measurements)
    assert "dT" in columns and out.shape[0] == s.n_frames
    np.testing.assert_allclose(_state_means(columns, out, ref.names), ref.mean, rtol=1e-13)


def _live_error(config_file, stdin_text, extra, monkeypatch, capsys) -> str:
    monkeypatch.setattr(sys, "stdin", stdio.StringIO(stdin_text))
    status = cli.main(["live", "--config", str(config_file), "--warmup", "0", "--quiet",
                       *extra])
    captured = capsys.readouterr()
    assert status == 1 and captured.out == ""
    err = captured.err.splitlines()
    assert len(err) == 1 and err[0].startswith("fbgfilter: error: ")
    return err[0]


def test_cli_live_level_errors(sim, config_file, monkeypatch, capsys):
    text = "\n".join(_lines(sim)[:4]) + "\n"
    wl_names = ",".join(["t"] + [f"wl_{j}_{k}" for j in range(20) for k in range(4)])
    cases = [
        # an explicit level that contradicts the header or --columns
        (text, ["--level", "wavelength"], "line 1: header: curvature columns (u1_*, u2_*), "
                                          "but --level wavelength; drop --level"),
        ("0.0," + ",".join(["1550"] * 80) + "\n", ["--level", "curvature", "--columns",
                                                   wl_names],
         "--columns: wavelength columns (wl_*_*), but --level curvature"),
        # no header line and no --columns: the level (and the layout) cannot be told
        ("\n".join(_lines(sim)[1:4]) + "\n", [], "line 1: no header line: the stream "
                                                  "starts with a frame"),
        ("# just a comment\n", [], "the stream ended before its header line"),
    ]
    for stdin_text, extra, fragment in cases:
        assert fragment in _live_error(config_file, stdin_text, extra, monkeypatch, capsys)


def test_cli_live_dropped_connection(sim, config_file, capsys):
    payload = ("\n".join(_lines(sim)[:6]) + "\n" + _lines(sim)[6][:20]).encode()
    port, th = _serve(payload)
    status = cli.main(["live", "--config", str(config_file), "--warmup", "0", "--quiet",
                       "--connect", f"{LOOPBACK}:{port}", "--timeout", "5"])
    th.join(5.0)
    captured = capsys.readouterr()
    assert status == 1
    assert captured.err.splitlines() == [
        "fbgfilter: error: connection closed in the middle of a line"]
    assert len(captured.out.splitlines()) == 6  # header + the 5 complete frames


def test_cli_live_connection_refused(config_file, capsys):
    s = socket.socket()
    s.bind((LOOPBACK, 0))
    port = s.getsockname()[1]
    s.close()
    assert cli.main(["live", "--config", str(config_file), "--connect",
                     f"{LOOPBACK}:{port}", "--timeout", "1"]) == 1
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 1 and err[0].startswith("fbgfilter: error: cannot connect to")


# --------------------------------------------------------------------------- 1 kHz, loopback
def _console_script() -> str:
    name = "fbgfilter.exe" if os.name == "nt" else "fbgfilter"
    path = Path(sysconfig.get_path("scripts")) / name
    found = str(path) if path.exists() else shutil.which("fbgfilter")
    if found is None:
        pytest.fail("console script 'fbgfilter' not found: install the project first")
    return found


def _env() -> dict[str, str]:
    env = dict(os.environ)  # the same fbgfilter (and numba cache) as this process
    root = str(Path(fg.__file__).resolve().parents[1])
    env["PYTHONPATH"] = os.pathsep.join(filter(None, [root, env.get("PYTHONPATH")]))
    return env


def test_live_socket_keeps_up_with_the_stream(tmp_path):
    """Stream 1000 frames (time stamps of a 1 kHz recording) through 127.0.0.1 into
    ``fbgfilter live`` (EKF): every frame gets an estimate line, the lag does not grow,
    and the estimates equal the offline run of the same tracker.

    The stream's wall-clock rate is 1 kHz where this machine's EKF step sustains twice
    that, else half the step rate measured here first (same tracker, same frames): the
    test is of keeping up with the input, not of this machine's speed, which
    ``benchmarks/bench_speed.py`` measures."""
    T = 1000
    s = simulate_scenario("moving-contact", rng=np.random.default_rng(5), frames=T,
                          rate=1000.0)
    ref_tracker = live.LiveEstimator(s.sensor, "ekf", loads=s.load_model, timescale=0.3
                                     ).offline_tracker(s.times[:1], s.measurements[:1])
    t0 = time.perf_counter()
    for k in range(200):
        ref_tracker.step(s.times[k], s.measurements[k])
    step_rate = 200 / (time.perf_counter() - t0)
    rate = min(1000.0, 0.5 * step_rate)
    cfg = tmp_path / "c.toml"
    io.write_config(io.Config(rod=s.rod, fiber=fg.MulticoreFiber(s.stations),
                              noise_std=s.noise, loads="point:1", method="ekf"), cfg)
    lines = [(ln + "\n").encode() for ln in _lines(s)]

    server = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    server.bind((LOOPBACK, 0))
    server.listen(1)
    server.settimeout(60.0)  # the subprocess imports and loads the compiled solver first
    port = server.getsockname()[1]
    proc = subprocess.Popen([_console_script(), "live", "--config", str(cfg), "--method",
                             "ekf", "--warmup", "0", "--timescale", "0.3", "--quiet",
                             "--connect", f"{LOOPBACK}:{port}", "--timeout", "10"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env=_env())
    received: list[tuple[float, str]] = []

    def read():
        for ln in proc.stdout:
            received.append((time.perf_counter(), ln))

    reader = threading.Thread(target=read, daemon=True)
    reader.start()
    sent = np.zeros(T)
    try:
        conn, _ = server.accept()
        with conn:
            conn.sendall(lines[0])
            deadline = time.perf_counter() + 10.0
            while not received and time.perf_counter() < deadline:  # the header line
                time.sleep(0.005)
            assert received, "no header line from fbgfilter live"
            start = time.perf_counter()
            for k in range(T):
                wait = start + k / rate - time.perf_counter()
                if wait > 0:
                    time.sleep(wait)
                sent[k] = time.perf_counter()
                conn.sendall(lines[k + 1])
        proc.wait(timeout=20.0)
        reader.join(5.0)
    finally:
        server.close()
        if proc.poll() is None:
            proc.kill()
            proc.wait(5.0)
    assert proc.returncode == 0, proc.stderr.read()
    assert abs((sent[-1] - sent[0]) - (T - 1) / rate) < 0.2  # we did stream at that rate
    columns, rows = _parse_output("".join(ln for _, ln in received))
    assert rows.shape[0] == T, "an estimate line for every frame"
    np.testing.assert_array_equal(rows[:, 0], s.times)
    lag = np.array([t for t, _ in received[1:]]) - sent
    early, late = np.median(lag[100:200]), np.median(lag[-100:])
    assert late < 0.25, f"lag {late:.3f} s at the end of the stream"
    assert late - early < 0.1, f"lag grew from {early:.3f} s to {late:.3f} s"

    ref = live.LiveEstimator(s.sensor, "ekf", loads=s.load_model, timescale=0.3
                             ).offline_tracker(
        s.times[:1], s.measurements[:1]).run(s.times, s.measurements)
    np.testing.assert_allclose(_state_means(columns, rows, ref.names), ref.mean, rtol=1e-12)
