"""``make docs`` (docs/make_api.py): its reference check catches a broken docstring reference."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def make_api():
    spec = importlib.util.spec_from_file_location("make_api", ROOT / "docs" / "make_api.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_a_broken_docstring_reference_is_caught(make_api, tmp_path, monkeypatch):
    (tmp_path / "refdemo.py").write_text(
        '"""Demo: :class:`Good` and :func:`helper` resolve, :class:`Missing` does not."""\n\n\n'
        "class Good:\n"
        '    """Has :meth:`run`, not :meth:`walk`."""\n\n'
        "    def run(self) -> None:\n"
        '        """Run."""\n\n\n'
        "def helper() -> None:\n"
        '    """See :class:`Good` and :mod:`refdemo`."""\n'
    )
    monkeypatch.syspath_prepend(str(tmp_path))
    try:
        broken = make_api.broken_references(make_api.load(["refdemo"]))
    finally:
        sys.modules.pop("refdemo", None)
    assert broken == {("refdemo", "", "Missing"), ("refdemo", "Good", "walk")}


def test_the_package_lists_every_public_module(make_api):
    names = make_api.module_names()
    for name in (
        "hqp_hybrid",
        "hqp_hybrid.sim",
        "hqp_hybrid.sim.paths",
        "hqp_hybrid.qp",
        "hqp_hybrid.formulation",
        "hqp_hybrid.robots",
        "hqp_hybrid.robots.spec",
    ):
        assert name in names
    assert not [n for n in names if any(p.startswith("_") for p in n.split("."))]
    # only the package's own folders: an install whose package path reaches the repository
    # root would list hqp_hybrid.hqp_hybrid, hqp_hybrid.tests, ...
    base = Path(importlib.util.find_spec("hqp_hybrid").origin).resolve().parents[1]
    for name in names:
        spec = importlib.util.find_spec(name)
        assert spec is not None and spec.origin is not None, name
        origin = Path(spec.origin).resolve().relative_to(base)
        stem = origin.parent if origin.name == "__init__.py" else origin.with_suffix("")
        assert stem.as_posix() == name.replace(".", "/"), (name, spec.origin)
