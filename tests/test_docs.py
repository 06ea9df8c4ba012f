"""docs/api.md is generated from the docstrings: it must match the code."""

import importlib.util
from pathlib import Path

DOCS = Path(__file__).resolve().parents[1] / "docs"


def test_api_reference_is_up_to_date():
    spec = importlib.util.spec_from_file_location("make_api", DOCS / "make_api.py")
    make_api = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(make_api)
    current = (DOCS / "api.md").read_text(encoding="utf-8")
    assert current == make_api.render(), ("docs/api.md is stale: run "
                                          "`python docs/make_api.py` and commit the result")
