"""The command line: every subcommand, ``--help`` and error handling.

Most tests call :func:`fbgfilter.cli.main` in-process (fast); a few run the installed
console script in a subprocess to check the entry point, the exit status seen by the
shell, and that ``import fbgfilter`` stays free of matplotlib, gtsam and filterpy.
The ``live`` command has its own tests in tests/test_live.py.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import sysconfig
from pathlib import Path

import numpy as np
import pytest

import fbgfilter as fg
from fbgfilter import cli

try:  # tests/ importable as a (namespace) package
    from tests import analytic as an
except ImportError:  # prepend import mode puts tests/ itself on sys.path
    try:
        import analytic as an
    except ImportError:
        sys.path.insert(0, str(Path(__file__).resolve().parent))
        import analytic as an

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def _table(stdout: str) -> np.ndarray:
    """The numeric rows (s mm, u1, u2, u3) of the curvature table in the demo output."""
    lines = stdout.splitlines()
    start = next(i for i, line in enumerate(lines) if line.split()[:2] == ["s", "[mm]"])
    rows = []
    for line in lines[start + 1:]:
        try:
            rows.append([float(x) for x in line.split()])
        except ValueError:
            break
    return np.array(rows)


def _tip_mm(stdout: str) -> np.ndarray:
    line = next(line for line in stdout.splitlines() if line.startswith("tip position"))
    inside = line.split("=", 1)[1].strip().removesuffix("mm").strip().strip("()")
    return np.array([float(x) for x in inside.split(",")])


# ---------------------------------------------------------------------------
# bend (the static rod)
# ---------------------------------------------------------------------------
def test_bend_writes_png_and_prints_table(tmp_path, capsys):
    out = tmp_path / "figs"
    assert cli.main(["bend", "--out", str(out)]) == 0
    captured = capsys.readouterr()
    assert captured.err == ""
    png = out / cli.FIGURE_NAME
    assert png.read_bytes()[:8] == PNG_MAGIC
    assert png.stat().st_size > 20_000  # a real drawing, not an empty canvas
    assert f"figure: {png}" in captured.out

    table = _table(captured.out)
    assert table.shape == (20, 4)
    np.testing.assert_allclose(table[:, 0], 1e3 * np.linspace(0.005, 0.195, 20), atol=0.05)
    u1, u2, u3 = table[:, 1], table[:, 2], table[:, 3]
    beyond = table[:, 0] > 120.0  # no load beyond the point force at 120 mm: m = 0, u = 0
    np.testing.assert_array_equal(table[beyond, 1:], 0.0)
    # signs (docs/conventions.md): a force along +x gives u2 > 0, a force along +y u1 < 0
    assert np.all(u2[~beyond] > 0.0)
    assert np.all(u1[table[:, 0] < 60.0] < 0.0)
    # isotropic rod, no applied moment about the axis: (d3·m)' = d3'·m = 0, so u3 = 0
    np.testing.assert_array_equal(u3, 0.0)
    tip = _tip_mm(captured.out)
    assert tip[0] > 0.0 and tip[1] > 0.0  # bent towards +x and +y
    assert tip[2] < 200.0 and np.linalg.norm(tip) < 200.0  # inextensible rod


def test_bend_small_loads_match_euler_bernoulli(tmp_path, capsys):
    """With small custom loads the printed curvature and tip deflection are linear theory."""
    ei = cli.DEMO_ROD.EI
    f, a = 0.01, 0.12          # N along +x at 120 mm
    q, c0, c1 = 0.2, 0.04, 0.08  # N/m along +y on [40, 80] mm
    argv = ["bend", "--out", str(tmp_path), "--no-figure",
            "--point", str(a), str(f), "0", "0", "--dist", str(c0), str(c1), "0", str(q), "0"]
    assert cli.main(argv) == 0
    out = capsys.readouterr().out
    table = _table(out)
    s = table[:, 0] / 1e3
    # a force along +y appears in u1 with the opposite sign (tests/analytic.py)
    u1_ref = -an.euler_bernoulli_interval_load_curvature(s, q, c0, c1, ei)
    u2_ref = an.euler_bernoulli_point_load_curvature(s, f, a, ei)
    # printed to 1e-4 1/m; geometric nonlinearity at FL²/EI ≈ 0.05 is below 1e-3 here
    np.testing.assert_allclose(table[:, 1], u1_ref, atol=1e-3)
    np.testing.assert_allclose(table[:, 2], u2_ref, atol=1e-3)
    length = cli.DEMO_ROD.length
    x_tip = f * a ** 2 * (3 * length - a) / (6 * ei)  # point load at a, deflection at L
    assert _tip_mm(out)[0] == pytest.approx(1e3 * x_tip, rel=5e-3)
    assert not (tmp_path / cli.FIGURE_NAME).exists()  # --no-figure


# ---------------------------------------------------------------------------
# help
# ---------------------------------------------------------------------------
@pytest.mark.parametrize("argv", [["--help"]] + [[c.name, "--help"] for c in cli.COMMANDS])
def test_help_states_units(argv, capsys):
    """Each command's help has its own units paragraph (the bend command's N/m is not in
    the others), the top-level help the general one."""
    assert cli.main(argv) == 0
    text = " ".join(capsys.readouterr().out.split())
    assert "usage: fbgfilter" in text
    paragraph = cli.COMMAND_UNITS.get(argv[0], cli.UNITS) if len(argv) > 1 else cli.UNITS
    assert "".join(paragraph.split()) in "".join(text.split())   # argparse wraps at "-"
    if argv[0] != "bend":
        assert "N/m" not in text and "bend command" not in text


def test_demo_and_simulate_share_the_default_seed():
    parser = cli.build_parser()
    assert parser.parse_args(["demo"]).seed == parser.parse_args(["simulate"]).seed \
        == cli.DEFAULT_SEED


def test_version(capsys):
    assert cli.main(["--version"]) == 0
    assert fg.__version__ in capsys.readouterr().out


# ---------------------------------------------------------------------------
# bad input: non-zero exit, one line on stderr, no traceback
# ---------------------------------------------------------------------------
@pytest.mark.parametrize("argv, status, fragment", [
    ([], 2, "required"),
    (["frobnicate"], 2, "invalid choice"),
    (["bend", "--gratings", "abc"], 2, "invalid int value"),
    (["bend", "--point", "0.1", "1.0"], 2, "expected 4 arguments"),
    (["bend", "--bogus"], 2, "unrecognized arguments"),
    (["bend", "--gratings", "0", "--no-figure"], 1, "--gratings"),
    (["bend", "--point", "0.5", "0.1", "0", "0", "--no-figure"], 1, "[0, L]"),
    (["bend", "--point", "nan", "0.1", "0", "0", "--no-figure"], 1, "finite"),
    (["bend", "--dist", "0.08", "0.04", "0", "1", "0", "--no-figure"], 1, "greater than start"),
    (["demo", "--methods", "ukf,bogus"], 1, "unknown method 'bogus'"),
    (["demo", "--frames", "1", "--no-figure"], 1, "frames must be an integer >= 2"),
    (["simulate", "nowhere", "--out", "x.csv"], 2, "invalid choice"),
    (["simulate"], 2, "--out"),
    (["simulate", "--out", "x.csv", "--dropout", "2"], 1, "dropout must be a probability"),
    (["simulate", "--out", "x.csv", "--noise-std", "-1"], 1, "noise_std"),
])
def test_bad_input_gives_one_line_error(argv, status, fragment, capsys, tmp_path,
                                       monkeypatch):
    monkeypatch.chdir(tmp_path)  # nothing may be written, but never into the repository
    assert cli.main(argv) == status
    captured = capsys.readouterr()
    assert captured.out == ""
    lines = captured.err.splitlines()
    assert len(lines) == 1, captured.err
    assert lines[0].startswith("fbgfilter: ")
    assert fragment in lines[0]


def test_out_is_a_file_gives_one_line_error(tmp_path, capsys):
    blocker = tmp_path / "not_a_dir"
    blocker.write_text("")
    assert cli.main(["bend", "--out", str(blocker)]) == 1
    lines = capsys.readouterr().err.splitlines()
    assert len(lines) == 1 and lines[0].startswith("fbgfilter: error:")


def test_convergence_error_gives_one_line_error(monkeypatch, capsys):
    def fail(*args, **kwargs):
        raise fg.ConvergenceError("rod solve failed for load set 0 of 1:\nsomething")

    monkeypatch.setattr(cli, "solve_static", fail)
    assert cli.main(["bend", "--no-figure"]) == 1
    lines = capsys.readouterr().err.splitlines()
    assert len(lines) == 1 and lines[0].startswith("fbgfilter: rod solve failed:")


# ---------------------------------------------------------------------------
# the installed console script, in a subprocess
# ---------------------------------------------------------------------------
def _console_script() -> str:
    name = "fbgfilter.exe" if os.name == "nt" else "fbgfilter"
    path = Path(sysconfig.get_path("scripts")) / name
    found = str(path) if path.exists() else shutil.which("fbgfilter")
    if found is None:
        pytest.fail("console script 'fbgfilter' not found: install the project "
                    "(pip install .) before running the tests")
    return found


def _env() -> dict[str, str]:
    # Import the same fbgfilter as this test process so that the subprocess reuses its
    # numba cache (a different copy of _kernel.py would compile again, 30-60 s).
    env = dict(os.environ)
    root = str(Path(fg.__file__).resolve().parents[1])
    env["PYTHONPATH"] = os.pathsep.join(filter(None, [root, env.get("PYTHONPATH")]))
    return env


def test_console_script_bend(tmp_path):
    res = subprocess.run([_console_script(), "bend", "--out", str(tmp_path)],
                         capture_output=True, text=True, env=_env(), timeout=600)
    assert res.returncode == 0, res.stderr
    assert (tmp_path / cli.FIGURE_NAME).read_bytes()[:8] == PNG_MAGIC
    assert _table(res.stdout).shape == (20, 4)


def test_console_script_bad_input(tmp_path):
    res = subprocess.run([_console_script(), "bend", "--gratings", "-3"],
                         capture_output=True, text=True, env=_env(), timeout=600,
                         cwd=tmp_path)
    assert res.returncode == 1
    assert len(res.stderr.splitlines()) == 1 and "Traceback" not in res.stderr
    assert not any(tmp_path.iterdir())  # nothing written on failure


def test_import_does_not_load_heavy_dependencies():
    heavy = ("matplotlib", "gtsam", "filterpy")
    code = ("import sys, fbgfilter, fbgfilter.cli, fbgfilter.scenarios, fbgfilter.live; "
            "cli = fbgfilter.cli.build_parser(); "
            f"print(','.join(m for m in {heavy!r} if m in sys.modules))")
    res = subprocess.run([sys.executable, "-c", code], env=_env(), timeout=300,
                         capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    assert res.stdout.strip() == "", f"import fbgfilter loaded {res.stdout.strip()}"


# ---------------------------------------------------------------------------
# simulate -> estimate -> compare -> plot
# ---------------------------------------------------------------------------
FRAMES = 60


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    """A small simulated curvature recording (moving contact, 60 frames at 100 Hz) and
    its configuration, written by ``fbgfilter simulate``."""
    folder = tmp_path_factory.mktemp("rec")
    rec, cfg = folder / "rec.csv", folder / "rec.toml"
    assert cli.main(["simulate", "moving-contact", "--out", str(rec), "--frames",
                     str(FRAMES), "--seed", "3"]) == 0
    return rec, cfg


@pytest.fixture(scope="module")
def ukf_estimates(recording, tmp_path_factory):
    rec, cfg = recording
    out = tmp_path_factory.mktemp("est") / "ukf.csv"
    assert cli.main(["estimate", str(rec), "--config", str(cfg), "--method", "ukf",
                     "--out", str(out), "--quiet"]) == 0
    return out


def test_methods_are_the_trackers_and_snapshot():
    from fbgfilter.estimators import tracking

    assert cli.METHODS == ("snapshot",) + tuple(tracking.METHODS)


def test_simulate_writes_recording_and_config(recording, capsys):
    from fbgfilter import io
    from fbgfilter.scenarios import simulate_scenario

    rec, cfg = recording
    data, config = io.read_recording(rec), io.load_config(cfg)
    sim = simulate_scenario("moving-contact", rng=np.random.default_rng(3), frames=FRAMES)
    # the files hold exactly the simulation of the same seed, and the truth
    np.testing.assert_array_equal(data.times, sim.times)
    np.testing.assert_array_equal(data.data, sim.data)
    np.testing.assert_array_equal(data.truth, sim.truth)
    assert data.truth_names == ("p0.s", "p0.fx", "p0.fy")
    np.testing.assert_array_equal(config.stations, sim.stations)
    assert config.loads == "point:1" and config.noise_std == 0.02
    assert config.rod.EI == pytest.approx(cli.DEMO_ROD.EI)


def test_simulate_list_names_every_scenario(capsys):
    from fbgfilter.scenarios import SCENARIOS

    assert cli.main(["simulate", "--list"]) == 0
    out = capsys.readouterr().out
    for name, sc in SCENARIOS.items():
        assert any(line.split()[:2] == [name, sc.loads] for line in out.splitlines())


def test_estimate_equals_track_with_defaults(recording, ukf_estimates):
    """`fbgfilter estimate` is fg.track with its default tuning, written to CSV + NPZ."""
    from fbgfilter import io
    from fbgfilter.estimators.tracking import track

    rec, cfg = recording
    data, config = io.read_recording(rec), io.load_config(cfg)
    ref = track(config.sensor("curvature"), data.times, data.data, loads="point:1",
                method="ukf")
    got = io.read_estimates(ukf_estimates)
    np.testing.assert_allclose(got.mean, ref.mean, rtol=1e-9, atol=1e-15)
    np.testing.assert_allclose(got.cov, ref.cov, rtol=1e-9, atol=1e-20)


def test_estimate_snapshot_auto_fixed_chooses_point_load(recording, tmp_path, capsys):
    from fbgfilter import io
    from fbgfilter.estimators.snapshot import estimate_snapshot

    rec, cfg = recording
    out = tmp_path / "snap.csv"
    assert cli.main(["estimate", str(rec), "--config", str(cfg), "--method", "snapshot",
                     "--loads", "auto-fixed", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "loads auto-fixed: point:1" in printed
    got = io.read_estimates(out)
    assert got.names == ("p0.s", "p0.fx", "p0.fy")
    data, config = io.read_recording(rec), io.load_config(cfg)
    first = estimate_snapshot(config.sensor("curvature"), data.data[0], "point:1")
    np.testing.assert_allclose(got.mean[0], first.mean, rtol=1e-9)
    np.testing.assert_allclose(got.cov[0], first.cov, rtol=1e-9)


def _table_rows(text: str) -> dict[str, list[str]]:
    lines = text.splitlines()
    start = next(i for i, ln in enumerate(lines) if ln.startswith("method"))
    rows = {}
    for ln in lines[start + 2:]:
        parts = ln.split()
        if not parts or parts[0] not in cli.METHODS:
            break
        rows[parts[0]] = parts[1:]
    return rows


def test_compare_scores_each_method(recording, tmp_path, capsys):
    from fbgfilter import io
    from fbgfilter.scenarios import score

    rec, cfg = recording
    out = tmp_path / "cmp"
    assert cli.main(["compare", str(rec), "--config", str(cfg), "--methods",
                     "snapshot,ekf,smoother", "--out", str(out), "--quiet"]) == 0
    rows = _table_rows(capsys.readouterr().out)
    assert list(rows) == ["snapshot", "ekf", "smoother"]
    truth = io.read_recording(rec).truth
    for method, cells in rows.items():
        acc = score(io.read_estimates(out / f"rec_{method}.csv"), truth)
        # printed: force RMSE mN, location RMSE mm, coverage %, rate
        assert float(cells[0]) == pytest.approx(1e3 * acc.force_rmse, abs=6e-4)
        assert float(cells[1]) == pytest.approx(1e3 * acc.location_rmse, abs=6e-4)
        assert float(cells[2]) == pytest.approx(100 * acc.coverage, abs=0.06)
        assert cells[4] == f"{acc.n_frames}/{FRAMES}"   # frames scored
        assert float(cells[5]) > 0
        # sanity against the noise scale: the Cramér–Rao force std is ~0.7 mN here
        assert 0.1 < float(cells[0]) < 5.0
    assert (out / "rec_compare.png").read_bytes()[:8] == PNG_MAGIC


def test_plot_writes_figures(recording, ukf_estimates, tmp_path, capsys):
    rec, _ = recording
    second = tmp_path / "copy.csv"
    second.write_bytes(ukf_estimates.read_bytes())
    second.with_suffix(".npz").write_bytes(ukf_estimates.with_suffix(".npz").read_bytes())
    out = tmp_path / "figs"
    assert cli.main(["plot", str(ukf_estimates), str(second), "--recording", str(rec),
                     "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    for name in ("ukf.png", "copy.png", "ukf_vs_copy.png"):   # overlay named from inputs
        png = out / name
        assert png.read_bytes()[:8] == PNG_MAGIC and png.stat().st_size > 20_000
        assert f"figure: {png}" in printed


def test_demo_tracks_and_reports(tmp_path, capsys):
    out = tmp_path / "demo"
    assert cli.main(["demo", "--out", str(out), "--frames", "60", "--quiet"]) == 0
    text = capsys.readouterr().out
    rows = _table_rows(text)
    assert list(rows) == ["ukf", "smoother"]
    for cells in rows.values():
        force_mn, loc_mm, coverage = float(cells[0]), float(cells[1]), float(cells[2])
        assert 0.05 < force_mn < 5.0 and 0.01 < loc_mm < 2.0 and 50.0 <= coverage <= 100.0
    for name in ("demo_recording.csv", "demo_config.toml", "demo_ukf.csv", "demo_ukf.npz",
                 "demo_smoother.csv", "demo_smoother.npz"):
        assert (out / name).is_file(), name
    for name in ("demo_tracking.png", "demo_compare.png", "demo_frame.png"):
        assert (out / name).read_bytes()[:8] == PNG_MAGIC


def test_estimate_wavelength_recording(tmp_path, capsys):
    """A wavelength recording (nm, with a temperature drift) is tracked with a dT state."""
    from fbgfilter import io

    rec = tmp_path / "wl.csv"
    assert cli.main(["simulate", "ramp", "--level", "wavelength", "--frames", "8",
                     "--gratings", "8", "--out", str(rec)]) == 0
    data = io.read_recording(rec)
    assert data.level == "wavelength" and data.data.shape == (8, 8, 4)
    assert np.all(np.abs(data.data - 1550.0) < 1.0)  # nm
    out = tmp_path / "wl_est.csv"
    assert cli.main(["estimate", str(rec), "--config", str(rec.with_suffix(".toml")),
                     "--method", "ekf", "--out", str(out), "--quiet"]) == 0
    est = io.read_estimates(out)
    # θ and dT (then their rates if the tuning chose constant velocity on these 8 frames)
    assert est.names[:4] == ("p0.s", "p0.fx", "p0.fy", "dT")
    # the contact of "ramp" sits at 0.6 L = 120 mm
    np.testing.assert_allclose(est.locations[:, 0], 0.12, atol=5e-3)


# ---------------------------------------------------------------------------
# bad input on the estimation commands: exit status 1, one line on stderr
# ---------------------------------------------------------------------------
def _bad_cases(rec: Path, cfg: Path, est: Path, tmp: Path):
    from fbgfilter import io

    small = io.Config(rod=cli.DEMO_ROD, fiber=fg.MulticoreFiber(np.linspace(0.01, 0.19, 10)))
    io.write_config(small, tmp / "ten.toml")
    (tmp / "garbage.csv").write_text("t,u1_0,u2_0\n0.0,abc,1\n")
    short = tmp / "short.csv"
    data = io.read_recording(rec)
    io.write_recording(short, data.times[:10], curvature=data.data[:10])
    e = ["estimate", str(rec), "--config", str(cfg), "--out", str(tmp / "e.csv"), "--quiet"]
    return [
        (["estimate", str(tmp / "missing.csv"), "--config", str(cfg), "--out",
          str(tmp / "e.csv")], "missing.csv: no such file"),
        (["estimate", str(rec), "--config", str(tmp / "nope.toml"), "--out",
          str(tmp / "e.csv")], "nope.toml: no such file"),
        (e + ["--method", "bogus"], "unknown method 'bogus'"),
        (e + ["--loads", "point:x"], "--loads: bad load count"),
        (e + ["--loads", "banana:1"], "unknown load kind 'banana'"),
        (e + ["--loads", "none"], "no loads to estimate"),
        (e + ["--method", "smoother", "--loads", "auto"],
         "needs snapshot or a Kalman method"),
        (e + ["--method", "ukf", "--loads", "auto", "--process-noise", "1,1,1"],
         "--loads auto takes --process-noise auto or rod"),
        (e + ["--method", "ukf", "--loads", "auto", "--process-from", str(est)],
         "--process-from does not apply to --loads auto"),
        (["estimate", str(rec), "--config", str(tmp / "ten.toml"), "--out",
          str(tmp / "e.csv")], "has 20 stations but the configuration"),
        (e + ["--method", "fixed-lag", "--lag", "0"], "--lag: must be a positive time in s"),
        (e + ["--method", "ukf", "--tune-frames", "2"], "--tune-frames: must be an integer"),
        (e + ["--method", "ukf", "--gate", "1.5"], "--gate must be a gate probability"),
        (e + ["--method", "ukf", "--gate", "often"], "--gate must be a gate probability"),
        (e + ["--method", "smoother", "--gate", "0.99"], "--gate does not apply to smoother"),
        (e + ["--method", "ukf", "--robust", "1.345"], "--robust does not apply to ukf"),
        (e + ["--method", "smoother", "--robust", "-1"], "--robust must be a positive"),
        (e + ["--method", "ukf", "--process-noise", "1e-6,1e-3"],
         "2 values for 3 θ components (p0.s, p0.fx, p0.fy)"),
        (e + ["--method", "ukf", "--process-noise", "lots"], "--process-noise must be auto"),
        (e + ["--method", "ukf", "--process-noise", "1,-1,1"], "non-negative"),
        (e + ["--method", "ukf", "--lag", "0.2"], "--lag does not apply to ukf"),
        (e + ["--method", "snapshot", "--process", "random_walk"],
         "--process does not apply to snapshot"),
        (["estimate", str(rec), "--config", str(cfg), "--out", str(tmp / "garbage.csv" / "e.csv")],
         "exists and is not a folder"),
        (["compare", str(rec), "--config", str(cfg), "--methods", "ekf,ukf", "--robust", "2"],
         "--robust does not apply to ekf, ukf"),
        (["estimate", str(rec), "--config", str(cfg), "--out", str(tmp / "e.npz")],
         "--out must be the CSV"),
        (["estimate", str(tmp / "garbage.csv"), "--config", str(cfg), "--out",
          str(tmp / "e.csv")], "'abc' is not a number"),
        (["compare", str(rec), "--config", str(cfg), "--methods", "ukf,ukf"],
         "names a method twice"),
        (["compare", str(rec), "--config", str(cfg), "--methods", "ekf,isam2", "--loads",
          "auto"], "needs snapshot or a Kalman method"),
        (["live", "--config", str(cfg), "--loads", "auto", "--method", "fixed-lag"],
         "needs snapshot or a Kalman method"),
        (["live", "--config", str(cfg), "--loads", "auto", "--warmup", "50"],
         "--warmup does not apply to --loads auto"),
        (["live", "--config", str(cfg), "--loads", "auto-fixed"],
         "a live stream has none in advance"),
        (["plot", str(tmp / "missing.csv")], "read_estimates needs the .npz"),
        (["plot", str(est), "--recording", str(short), "--out", str(tmp)],
         "10 frames but the estimates have 60"),
        (["live", "--config", str(cfg), "--method", "smoother"], "online method"),
    ]


def test_estimation_commands_bad_input(recording, ukf_estimates, tmp_path, capsys):
    rec, cfg = recording
    for argv, fragment in _bad_cases(rec, cfg, ukf_estimates, tmp_path):
        status = cli.main(argv)
        captured = capsys.readouterr()
        lines = captured.err.splitlines()
        assert status == 1, (argv, captured.err)
        assert len(lines) == 1, (argv, captured.err)
        assert lines[0].startswith("fbgfilter: ") and fragment in lines[0], (argv, lines)
        assert "Traceback" not in captured.err
    assert not (tmp_path / "e.csv").exists()


# ---------------------------------------------------------------------------
# progress and warnings
# ---------------------------------------------------------------------------
def test_progress_reports_only_when_enabled():
    import io as stdio

    on = stdio.StringIO()
    p = cli.Progress(enabled=True, stream=on)       # a bar (tqdm) as on a terminal
    with p.stage("work"):
        p.count(5, 10)
    text = on.getvalue()
    assert text.startswith("work ...") and "/10 [" in text and "work: done in" in text
    pipe = stdio.StringIO()
    q = cli.Progress(stream=pipe)  # a StringIO is not a terminal: one summary line
    with q.stage("work"):
        q.count(1, 2)
    assert not q.enabled and q.summary
    assert pipe.getvalue().count("\n") == 1 and pipe.getvalue().startswith("work: done in")
    failing = stdio.StringIO()
    f = cli.Progress(stream=failing)
    with pytest.raises(RuntimeError):
        with f.stage("work"):
            raise RuntimeError("boom")
    assert failing.getvalue() == ""  # the error line follows, not "done"
    quiet = cli.Progress(enabled=None, stream=on, quiet=True)
    assert not quiet.enabled and not quiet.summary
    silent = stdio.StringIO()
    with cli.Progress(enabled=False, stream=silent).stage("work"):
        pass
    assert silent.getvalue() == ""


def test_warnings_are_one_line(monkeypatch, capsys):
    import warnings

    real = cli.solve_static

    def warn_then_solve(*args, **kwargs):
        warnings.warn("something\nodd happened", RuntimeWarning)
        return real(*args, **kwargs)

    monkeypatch.setattr(cli, "solve_static", warn_then_solve)
    assert cli.main(["bend", "--no-figure"]) == 0
    err = capsys.readouterr().err.splitlines()
    assert err and all(line == "fbgfilter: warning: something odd happened" for line in err)


# ---------------------------------------------------------------------------
# issue 12: options, partial failures, missing data, output folders
# ---------------------------------------------------------------------------
def test_options_from_the_command_line_override_the_configuration(tmp_path):
    """Precedence: command line > [estimation] key > default; every knob resolved."""
    from fbgfilter import io

    cfg = io.Config(rod=cli.DEMO_ROD, fiber=fg.MulticoreFiber(np.linspace(0.01, 0.19, 10)),
                    process="random_walk", process_noise=(1e-6, 1e-3, 1e-3), robust=2.0,
                    gate=0.99, lag=0.3, tune_frames=50)
    path = io.write_config(cfg, tmp_path / "c.toml")
    cfg = io.load_config(path)
    parser = cli.build_parser()
    args = parser.parse_args(["estimate", "r.csv", "--config", "c.toml", "--out", "e.csv"])
    opts = cli.estimation_options(args, cfg)
    assert (opts.process, opts.process_noise, opts.robust, opts.gate, opts.lag,
            opts.tune_frames) == ("random_walk", (1e-6, 1e-3, 1e-3), 2.0, 0.99, 0.3, 50)
    assert opts.explicit == frozenset()
    args = parser.parse_args(["estimate", "r.csv", "--config", "c.toml", "--out", "e.csv",
                              "--robust", "off", "--gate", "off", "--lag", "0.05",
                              "--process", "auto", "--process-noise", "rod",
                              "--tune-frames", "9"])
    opts = cli.estimation_options(args, cfg)
    assert (opts.process, opts.process_noise, opts.robust, opts.gate, opts.lag,
            opts.tune_frames) == ("auto", "rod", False, False, 0.05, 9)
    default = cli.estimation_options(parser.parse_args(
        ["estimate", "r.csv", "--config", "c.toml", "--out", "e.csv"]), None)
    assert default == cli.EstimationOptions()
    # the applicable ones per method (a config key that does not apply is not used)
    # (axial applies to every method)
    assert set(opts.for_method("ukf")) == {"process", "process_noise", "tune_frames", "gate",
                                           "axial"}
    assert set(opts.for_method("fixed-lag")) == {"process", "process_noise", "tune_frames",
                                                 "robust", "lag", "axial"}
    assert set(opts.for_method("snapshot")) == {"robust", "axial"}


def test_compare_reports_a_failing_method_and_writes_the_others(recording, tmp_path,
                                                               capsys, monkeypatch):
    rec, cfg = recording
    real = cli.track

    def failing(*args, **kwargs):
        if kwargs.get("method") == "smoother":
            raise RuntimeError("Indeterminate linear system detected while working near "
                               "variable 8646911284551352320 (Symbol: x0).")
        return real(*args, **kwargs)

    monkeypatch.setattr(cli, "track", failing)
    out = tmp_path / "cmp"
    status = cli.main(["compare", str(rec), "--config", str(cfg), "--methods",
                       "ekf,smoother,snapshot", "--tune-frames", "20", "--out", str(out),
                       "--quiet"])
    captured = capsys.readouterr()
    assert status == 1
    err = captured.err.splitlines()
    assert len(err) == 1 and "1 of 3 methods failed (smoother)" in err[0]
    line = next(ln for ln in captured.out.splitlines() if ln.startswith("smoother"))
    assert "failed: Indeterminate linear system" in line
    assert set(_table_rows(captured.out)) == {"ekf", "smoother", "snapshot"}
    assert (out / "rec_ekf.csv").exists() and (out / "rec_snapshot.csv").exists()
    assert not (out / "rec_smoother.csv").exists()
    assert (out / "rec_compare.png").read_bytes()[:8] == PNG_MAGIC
    assert f"(created folder {out})" in captured.out


def test_missing_data_is_counted_once_and_dropped_frames_are_not_rejections(
        recording, tmp_path, capsys):
    """One dropped frame and 3 NaN cells in 2 other frames: one line says so (singular
    where it is one), the summary tells the dropped frame from rejections, and the
    snapshot estimates are scored over the 59 frames that have one (no NaN RMSE)."""
    from fbgfilter import io

    rec, cfg = recording
    data = io.read_recording(rec)
    z = np.array(data.data)
    z[10] = np.nan
    z[20, 3, 0] = z[20, 4, 1] = z[30, 0, 0] = np.nan
    holey = tmp_path / "holey.csv"
    io.write_recording(holey, data.times, curvature=z, truth=data.truth,
                       truth_names=data.truth_names)
    out = tmp_path / "new" / "e.csv"
    assert cli.main(["estimate", str(holey), "--config", str(cfg), "--method", "snapshot",
                     "--out", str(out), "--quiet"]) == 0
    text = capsys.readouterr().out
    lines = [ln for ln in text.splitlines() if "NaN" in ln]
    assert lines == [f"missing data: 1 dropped frame (every value NaN) and 3 NaN cells in "
                     f"2 other frames (missing gratings), of {FRAMES} frames"]
    assert ("0 frames without an estimate (the fit failed or too few gratings), 1 dropped "
            "frame (no data)") in text
    row = _table_rows(text)["snapshot"]
    assert row[4] == f"{FRAMES - 1}/{FRAMES}" and np.isfinite(float(row[0]))
    assert f"(created folder {out.parent})" in text


def test_robust_off_and_on_reach_the_smoother(tmp_path):
    """--robust off is a Gaussian smoother (no frame down-weighted), --robust 1.345 a
    Huber one that down-weights the outlier frames of the recording."""
    from fbgfilter import io

    rec = tmp_path / "out.csv"
    assert cli.main(["simulate", "moving-contact", "--out", str(rec), "--frames", "40",
                     "--outliers", "0.15", "--seed", "2"]) == 0
    data, config = cli.read_inputs(rec, rec.with_suffix(".toml"))
    sensor = cli.recording_sensor(config, data)
    proc, _ = cli.tune_process(sensor, data, "point:1", tune_frames=40)
    weights = {}
    for robust in (False, 1.345):
        run = cli.estimate_recording(sensor, data, "smoother", "point:1", process=proc,
                                     robust=robust)
        weights[robust] = np.asarray(run.series.diagnostics["robust_weight"], float)
    assert np.all(weights[False][np.isfinite(weights[False])] == 1.0)
    assert np.sum(weights[1.345] < 0.9) >= 1
    assert io.read_recording(rec).n_frames == 40


def test_long_library_messages_are_cut_to_their_first_sentence():
    err = RuntimeError("Indeterminate linear system detected while working near variable "
                       "8646911284551352320 (Symbol: x0). Thrown when a linear system is "
                       "ill-posed. " + "More text. " * 60)
    assert cli._one_line(err) == ("Indeterminate linear system detected while working near "
                                  "variable 8646911284551352320 (Symbol: x0).")
    short = ValueError("a short message. With two sentences.")
    assert cli._one_line(short) == "a short message. With two sentences."


def _graphs_are_conditioned() -> bool:
    """The factor graphs of issue 12 (robust by default, QR elimination)."""
    from fbgfilter.estimators import graph

    return hasattr(graph, "DEFAULT_ROBUST")


@pytest.mark.skipif(not _graphs_are_conditioned(),
                    reason="needs the issue-12 factor graphs (branch i12-graph)")
@pytest.mark.parametrize("scenario, frames, methods", [
    ("ramp", 500, "isam2,fixed-lag"), ("appear-disappear", 200, "smoother,isam2,fixed-lag")])
def test_graph_methods_do_not_fail_on_a_load_that_stops_or_vanishes(scenario, frames,
                                                                   methods, tmp_path, capsys):
    """Issue 12: ramp (1000 frames in the issue; 500 fail the same way before the fix:
    constant velocity on a load that stops) made isam2 and fixed-lag fail with gtsam's
    'Indeterminate linear system'; a load whose magnitude reaches zero
    (appear-disappear) is the other case. Through the CLI the graph methods run and give
    finite estimates."""
    from fbgfilter import io

    rec = tmp_path / "r.csv"
    assert cli.main(["simulate", scenario, "--frames", str(frames), "--out", str(rec)]) == 0
    out = tmp_path / "cmp"
    status = cli.main(["compare", str(rec), "--config", str(rec.with_suffix(".toml")),
                       "--methods", methods, "--out", str(out), "--quiet"])
    captured = capsys.readouterr()
    assert status == 0, captured.err
    assert "failed" not in captured.out
    for m in methods.split(","):
        series = io.read_estimates(out / f"r_{m}.csv")
        assert np.all(np.isfinite(series.mean)) and np.all(np.isfinite(series.cov))


def test_estimate_snapshot_robust_is_not_pulled_by_outliers(recording, tmp_path, capsys):
    """Two components of frame 30 at 50 σ: the Gaussian snapshot is pulled at that frame,
    --robust 1.345 is not (force error < half the Gaussian one, and within 3 σ), and the
    summary says how many components were down-weighted."""
    from fbgfilter import io

    rec, cfg = recording
    data = io.read_recording(rec)
    z = np.array(data.data)
    z[30, 6, 0] += 50 * 0.02
    z[30, 14, 1] -= 50 * 0.02
    bad = tmp_path / "bad.csv"
    io.write_recording(bad, data.times, curvature=z, truth=data.truth,
                       truth_names=data.truth_names)
    err, sigma = {}, {}
    for robust in ("off", "1.345"):
        out = tmp_path / f"e_{robust}.csv"
        assert cli.main(["estimate", str(bad), "--config", str(cfg), "--method", "snapshot",
                         "--robust", robust, "--out", str(out), "--quiet"]) == 0
        text = capsys.readouterr().out
        assert ("robust (Huber, 1.345 σ)" in text) == (robust != "off")
        series = io.read_estimates(out)
        e = series.theta[30] - data.truth[30]
        err[robust] = np.linalg.norm(e[1:3])
        sigma[robust] = np.abs(e) / np.sqrt(np.diag(series.cov[30]))
    assert err["1.345"] < 0.5 * err["off"]
    assert np.all(sigma["1.345"] < 3) and np.max(sigma["off"]) > 3


def test_compare_reports_a_failed_tuning_for_every_tracker(recording, tmp_path, capsys,
                                                           monkeypatch):
    rec, cfg = recording

    def broken(*args, **kwargs):
        raise RuntimeError("singular innovation covariance")

    monkeypatch.setattr(cli, "tune_process", broken)
    out = tmp_path / "cmp"
    status = cli.main(["compare", str(rec), "--config", str(cfg), "--methods",
                       "snapshot,ekf,ukf", "--out", str(out), "--quiet"])
    captured = capsys.readouterr()
    assert status == 1
    assert "2 of 3 methods failed (ekf, ukf)" in captured.err
    for m in ("ekf", "ukf"):
        line = next(ln for ln in captured.out.splitlines() if ln.startswith(m + " "))
        assert "failed: process tuning failed: singular innovation covariance" in line
    assert (out / "rec_snapshot.csv").exists() and not (out / "rec_ekf.csv").exists()
