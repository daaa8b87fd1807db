"""The packages are layers (``vlab.LAYERS``): a module imports only from its own layer and the
layers below it, lazily imported modules included."""

from __future__ import annotations

import ast
from pathlib import Path

import vlab

PACKAGE = Path(vlab.__file__).resolve().parent
TOP_LEVEL = {"__init__": "core", "__main__": "cli", "cli": "cli", "cli_args": "cli"}


def layer_of(module: str) -> str:
    """The layer of a dotted module name inside vlab (``vlab.solve.stepper`` -> ``solve``)."""
    parts = module.split(".")
    if len(parts) == 1:
        return "core"
    return TOP_LEVEL.get(parts[1], parts[1])


def imports(path: Path) -> list[tuple[int, str]]:
    tree = ast.parse(path.read_text(encoding="utf-8"))
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out += [(node.lineno, a.name) for a in node.names if a.name.split(".")[0] == "vlab"]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            if node.module == "vlab":
                out += [(node.lineno, f"vlab.{a.name}") for a in node.names]
            elif node.module.split(".")[0] == "vlab":
                out.append((node.lineno, node.module))
    return out


def test_every_package_is_a_known_layer():
    packages = {p.name for p in PACKAGE.iterdir() if (p / "__init__.py").is_file()}
    assert packages <= set(vlab.LAYERS), packages - set(vlab.LAYERS)
    modules = {p.stem for p in PACKAGE.glob("*.py")}
    assert modules <= set(TOP_LEVEL), modules - set(TOP_LEVEL)


def test_imports_only_go_down():
    order = {name: i for i, name in enumerate(vlab.LAYERS)}
    wrong = []
    for path in sorted(PACKAGE.rglob("*.py")):
        rel = path.relative_to(PACKAGE.parent).with_suffix("")
        mine = layer_of(".".join(rel.parts).removesuffix(".__init__"))
        for line, target in imports(path):
            theirs = layer_of(target)
            if order[theirs] > order[mine]:
                wrong.append(f"{rel}.py:{line} ({mine}) imports {target} ({theirs})")
    assert not wrong, "upward imports:\n" + "\n".join(wrong)


def test_every_package_says_what_it_holds_and_may_import():
    for init in PACKAGE.glob("*/__init__.py"):
        doc = ast.get_docstring(ast.parse(init.read_text(encoding="utf-8"))) or ""
        assert len(doc) > 80 and "import" in doc, (
            f"{init.parent.name}: a one-paragraph docstring saying what it holds and what it may import"
        )
