"""The command line: ``fbgfilter demo``, ``--help`` and error handling.

Most tests call :func:`fbgfilter.cli.main` in-process (fast); a few run the installed
console script in a subprocess to check the entry point, the exit status seen by the
shell, and that ``import fbgfilter`` stays free of matplotlib.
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
# demo
# ---------------------------------------------------------------------------
def test_demo_writes_png_and_prints_table(tmp_path, capsys):
    out = tmp_path / "figs"
    assert cli.main(["demo", "--out", str(out)]) == 0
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


def test_demo_small_loads_match_euler_bernoulli(tmp_path, capsys):
    """With small custom loads the printed curvature and tip deflection are linear theory."""
    ei = cli.DEMO_ROD.EI
    f, a = 0.01, 0.12          # N along +x at 120 mm
    q, c0, c1 = 0.2, 0.04, 0.08  # N/m along +y on [40, 80] mm
    argv = ["demo", "--out", str(tmp_path), "--no-figure",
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
@pytest.mark.parametrize("argv", [["--help"], ["demo", "--help"]])
def test_help_states_units(argv, capsys):
    assert cli.main(argv) == 0
    text = capsys.readouterr().out
    assert "usage: fbgfilter" in text
    for unit in ("in m", "in N", "N/m", "1/m"):
        assert unit in text


def test_version(capsys):
    assert cli.main(["--version"]) == 0
    assert fg.__version__ in capsys.readouterr().out


# ---------------------------------------------------------------------------
# bad input: non-zero exit, one line on stderr, no traceback
# ---------------------------------------------------------------------------
@pytest.mark.parametrize("argv, status, fragment", [
    ([], 2, "required"),
    (["frobnicate"], 2, "invalid choice"),
    (["demo", "--gratings", "abc"], 2, "invalid int value"),
    (["demo", "--point", "0.1", "1.0"], 2, "expected 4 arguments"),
    (["demo", "--bogus"], 2, "unrecognized arguments"),
    (["demo", "--gratings", "0", "--no-figure"], 1, "--gratings"),
    (["demo", "--point", "0.5", "0.1", "0", "0", "--no-figure"], 1, "[0, L]"),
    (["demo", "--point", "nan", "0.1", "0", "0", "--no-figure"], 1, "finite"),
    (["demo", "--dist", "0.08", "0.04", "0", "1", "0", "--no-figure"], 1, "greater than start"),
])
def test_bad_input_gives_one_line_error(argv, status, fragment, capsys):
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
    assert cli.main(["demo", "--out", str(blocker)]) == 1
    lines = capsys.readouterr().err.splitlines()
    assert len(lines) == 1 and lines[0].startswith("fbgfilter: error:")


def test_convergence_error_gives_one_line_error(monkeypatch, capsys):
    def fail(*args, **kwargs):
        raise fg.ConvergenceError("rod solve failed for load set 0 of 1:\nsomething")

    monkeypatch.setattr(cli, "solve_static", fail)
    assert cli.main(["demo", "--no-figure"]) == 1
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


def test_console_script_demo(tmp_path):
    res = subprocess.run([_console_script(), "demo", "--out", str(tmp_path)],
                         capture_output=True, text=True, env=_env(), timeout=600)
    assert res.returncode == 0, res.stderr
    assert (tmp_path / cli.FIGURE_NAME).read_bytes()[:8] == PNG_MAGIC
    assert _table(res.stdout).shape == (20, 4)


def test_console_script_bad_input(tmp_path):
    res = subprocess.run([_console_script(), "demo", "--gratings", "-3"],
                         capture_output=True, text=True, env=_env(), timeout=600,
                         cwd=tmp_path)
    assert res.returncode == 1
    assert len(res.stderr.splitlines()) == 1 and "Traceback" not in res.stderr
    assert not any(tmp_path.iterdir())  # nothing written on failure


def test_import_does_not_load_matplotlib():
    code = ("import sys, fbgfilter, fbgfilter.cli; "
            "sys.exit('matplotlib' in sys.modules)")
    res = subprocess.run([sys.executable, "-c", code], env=_env(), timeout=300,
                         capture_output=True, text=True)
    assert res.returncode == 0, res.stderr or "import fbgfilter loaded matplotlib"
