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


def test_every_docs_page_is_in_the_nav():
    """Every page under docs/ is reachable from the site's navigation: MkDocs only informs, even
    with --strict, of a page it builds but links from nowhere (theory/accuracy.md and
    theory/selection.md were such pages)."""
    import re

    nav = (ROOT / "mkdocs.yml").read_text(encoding="utf-8").split("\nnav:\n", 1)[1].split("\nhooks:", 1)[0]
    listed = set(re.findall(r"([\w/]+\.md)\s*$", nav, flags=re.M))
    pages = {p.relative_to(ROOT / "docs").as_posix() for p in (ROOT / "docs").rglob("*.md")}
    assert pages - listed == set(), "pages missing from mkdocs.yml's nav"
    assert listed - pages == set(), "nav entries without a page"


def _fenced_blocks() -> list[tuple[str, str]]:
    """(file, code) of every fenced block of the README and the docs, continuation lines joined."""
    import re

    out = []
    for path in [ROOT / "README.md", *sorted((ROOT / "docs").rglob("*.md"))]:
        for code in re.findall(r"```[a-z]*\n(.*?)```", path.read_text(encoding="utf-8"), flags=re.S):
            out.append((path.relative_to(ROOT).as_posix(), code.replace("\\\n", " ")))
    return out


def test_the_documented_scene_examples_are_valid_scenes():
    """Every ``load_scene(FILE, overrides=...)`` and every ``vlab run|calibrate`` of a shipped
    scene with its ``--set`` items, ``--sensitivities`` and ``--vary`` parameters, as the README
    and the docs print them, passes the scene's validation (nothing is solved): a user copying
    an example meets no ConfigError.  (The rig's B changed its disc to the viscoelastic truth
    once, and four examples kept varying its E_MPa, which it no longer has.)"""
    import ast
    import re
    import shlex

    from vlab.api import load_scene
    from vlab.workflows.calibration.varied import parse_vary
    from vlab.workflows.runner import resolve

    checked, failures = 0, []
    for where, code in _fenced_blocks():
        for path, over in re.findall(r'load_scene\(\s*"([^"]+)"(?:,\s*overrides=(\{[^}]*\}))?', code):
            checked += 1
            try:
                load_scene(ROOT / path, ast.literal_eval(over) if over else None)
            except Exception as exc:  # noqa: BLE001 (every failure is reported with its file)
                failures.append((where, path, over, str(exc)))
        for line in code.splitlines():
            if not re.match(r"\s*(\.venv/bin/)?vlab (run|calibrate) ", line):
                continue
            words = [w for w in shlex.split(line.replace("[", " ").replace("]", " ")) if w != "..."]
            cmd = words[words.index("vlab") + 1 if "vlab" in words else 1]
            opts = {w: words[i + 1] for i, w in enumerate(words[:-1]) if w.startswith("--")}
            scene = opts.get("--scene") if cmd == "calibrate" else words[words.index(cmd) + 1]
            if not scene or not scene.startswith("rig_configs/"):
                continue  # a user's own file
            sets = [words[i + 1] for i, w in enumerate(words[:-1]) if w == "--set"]
            params = [p for p in (opts.get("--sensitivities") or opts.get("--vary") or "").split(",") if p]
            checked += 1
            try:
                load_scene(ROOT / scene, sets)
                if params:
                    parse_vary(params, resolve(ROOT / scene, sets)[0])  # numbers of the scene
            except Exception as exc:  # noqa: BLE001
                failures.append((where, line.strip(), str(exc)))
    assert not failures, failures
    assert checked >= 8, (checked, "examples found: the parser no longer sees them all")
