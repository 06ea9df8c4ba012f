"""Smoke test: every script in examples/ runs to completion.

Convention for examples (every ``examples/*.py`` is collected automatically):

* the script defines ``main(argv=None) -> int`` and calls it only under
  ``if __name__ == "__main__":`` (importing it must not run anything);
* ``main`` parses ``argv`` with argparse and accepts ``--out DIR``: every file it
  writes goes into DIR;
* it returns 0 (or None) on success and must not show windows (no ``plt.show()``;
  draw on an Agg canvas, e.g. :func:`fbgfilter.plot.rod_figure` or a
  ``matplotlib.figure.Figure`` with ``FigureCanvasAgg``);
* it should run in a few seconds: this test runs each one once on every CI run.

Each example is imported by path and ``main(["--out", tmp])`` is called with the
working directory set to a temporary folder, so a stray relative path cannot litter
the repository.
"""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest

EXAMPLES_DIR = Path(__file__).resolve().parents[1] / "examples"
EXAMPLES = sorted(p for p in EXAMPLES_DIR.glob("*.py") if not p.name.startswith("_"))


def _load(path: Path):
    spec = importlib.util.spec_from_file_location(f"fbgfilter_example_{path.stem}", path)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_examples_found():
    assert EXAMPLES, f"no example scripts found in {EXAMPLES_DIR}"


@pytest.mark.parametrize("path", EXAMPLES, ids=[p.stem for p in EXAMPLES])
def test_example_runs(path, tmp_path, monkeypatch, capsys):
    out = tmp_path / "out"
    work = tmp_path / "cwd"
    work.mkdir()
    monkeypatch.chdir(work)
    module = _load(path)
    assert callable(getattr(module, "main", None)), f"{path.name} has no main()"
    status = module.main(["--out", str(out)])
    assert status in (0, None), f"{path.name}: main returned {status!r}"
    assert capsys.readouterr().out.strip(), f"{path.name} printed nothing"
    written = [p for p in out.rglob("*") if p.is_file()] if out.exists() else []
    assert written, f"{path.name} wrote no output into --out"
    assert not any(work.iterdir()), f"{path.name} wrote outside --out: {list(work.iterdir())}"
