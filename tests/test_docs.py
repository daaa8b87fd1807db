"""The documentation site builds with warnings as errors (MkDocs --strict), with the API reference
from the docstrings and the scene reference from the schemas."""

from __future__ import annotations

import shutil
import subprocess
import sys

import pytest
from conftest import ROOT


@pytest.mark.slow
def test_docs_build_strict(tmp_path):
    pytest.importorskip("mkdocstrings", reason="the docs need: pip install -e '.[test]'")
    site = tmp_path / "site"
    argv = [sys.executable, "-m", "mkdocs", "build", "--strict", "--quiet", "-d", str(site)]
    out = subprocess.run(argv, cwd=ROOT, capture_output=True, text=True)
    assert out.returncode == 0, out.stdout + out.stderr
    api = (site / "reference" / "api" / "index.html").read_text(encoding="utf-8")
    assert "load_scene" in api and "calibrate" in api and "Returns" in api  # numpydoc sections
    scenes = (site / "reference" / "scenes" / "index.html").read_text(encoding="utf-8")
    from vlab.scenes import KINDS

    for name in KINDS:
        assert f"<code>{name}</code>" in scenes
    assert "<code>disc.E_MPa</code>" in scenes
    assert (site / "theory" / "contact" / "index.html").is_file()
    shutil.rmtree(site)
