"""The package's layout: imports flow one way down the pipeline, and no private name crosses a folder.

The folders, in pipeline order (``sketchfit/__init__.py`` says the same): a module may import
from its own folder and from folders before it, never from one after it; ``_private`` names
(and ``_private`` modules) stay inside their folder; scripts and the app use public names only.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

import sketchfit

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "sketchfit"
#: the folders (and top-level modules) in pipeline order; the base modules first
LAYERS = ("errors", "config", "progress", "cluster", "threads", "plugins", "core", "formats", "mocap", "render", "descriptor", "database", "retrieval",
          "refine", "fitting", "ui", "cli", "lab")


def module_name(path: Path) -> str:
    rel = path.relative_to(ROOT).with_suffix("")
    parts = rel.parts[:-1] if rel.name == "__init__" else rel.parts
    return ".".join(parts)


def layer_of(module: str) -> str:
    """``sketchfit.retrieval.session`` -> ``retrieval``."""
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else "__init__"


def imports(source: str, module: str = "", is_package: bool = False) -> list[tuple[int, str, list[str]]]:
    """``(line, absolute module, names imported from it)`` of every import of a sketchfit module in
    ``source``, the code of ``module`` (relative imports are resolved against it)."""
    tree = ast.parse(source)
    package = module if is_package else module.rpartition(".")[0]
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            if mod == "sketchfit" or mod.startswith("sketchfit."):
                out.append((node.lineno, mod, [a.name for a in node.names]))
        elif isinstance(node, ast.Import):
            out += [(node.lineno, a.name, []) for a in node.names if a.name.startswith("sketchfit.")]
    return out


def file_imports(path: Path) -> list[tuple[int, str, list[str]]]:
    me = module_name(path) if path.is_relative_to(PACKAGE) else ""
    return imports(path.read_text(encoding="utf-8"), me, path.name == "__init__.py")


def upward_imports(module: str, found) -> list[str]:
    """The imports of ``module`` from a layer after its own."""
    me = layer_of(module)
    if me == "__init__":
        return []
    rank = LAYERS.index(me)
    bad = []
    for line, mod, names in found:
        target = layer_of(mod)
        targets = ([n for n in names if n in LAYERS] or ["__init__"]) if target == "__init__" else [target]
        for t in targets:  # `from sketchfit import x`: the folder x
            if t == "__init__" or LAYERS.index(t) > rank:
                bad.append(f"line {line}: {me} imports {mod} {names} (layer {t!r} comes after {me!r})")
    return bad


def private_imports(module: str, found) -> list[str]:
    """The imports of ``_private`` names or modules of another folder."""
    me = layer_of(module)
    bad = []
    for line, mod, names in found:
        if layer_of(mod) == me:
            continue
        if any(p.startswith("_") for p in mod.split(".")) or any(n.startswith("_") for n in names):
            bad.append(f"line {line}: from {mod} import {', '.join(names)}")
    return bad


def package_files() -> list[Path]:
    return sorted(PACKAGE.rglob("*.py"))


def test_every_folder_and_top_level_module_has_a_layer():
    found = {p.relative_to(PACKAGE).parts[0].removesuffix(".py") for p in package_files()} - {"__init__"}
    assert found == set(LAYERS), f"unplaced: {found - set(LAYERS)}; gone: {set(LAYERS) - found}"


def test_the_package_docstring_gives_the_layers_and_the_glossary():
    doc = sketchfit.__doc__ or ""
    for layer in LAYERS:
        assert f"``{layer}" in doc, layer
    for letter in ("B ", "J ", "K ", "S ", "V ", "G ", "M x A", "D ", "P ", "Q ", "C "):
        assert f"``{letter.strip()}``" in doc or letter in doc, letter


@pytest.mark.parametrize("path", package_files(), ids=lambda p: str(p.relative_to(PACKAGE)))
def test_imports_flow_down_the_pipeline(path):
    bad = upward_imports(module_name(path), file_imports(path))
    assert not bad, "\n".join(bad)


@pytest.mark.parametrize("path", package_files(), ids=lambda p: str(p.relative_to(PACKAGE)))
def test_no_private_name_crosses_a_folder(path):
    bad = private_imports(module_name(path), file_imports(path))
    assert not bad, "\n".join(bad)


def script_files() -> list[Path]:
    return sorted((ROOT / "scripts").glob("*.py")) + [ROOT / "app.py"]


@pytest.mark.parametrize("path", script_files(), ids=lambda p: p.name)
def test_scripts_and_the_app_use_public_names_only(path):
    tree = ast.parse(path.read_text(encoding="utf-8"))
    modules = set()  # names bound to sketchfit modules
    bad = []
    for line, mod, names in file_imports(path):
        if any(p.startswith("_") for p in mod.split(".")) or any(n.startswith("_") for n in names):
            bad.append(f"line {line}: from {mod} import {', '.join(names)}")
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and (node.module or "").startswith("sketchfit"):
            modules |= {a.asname or a.name for a in node.names}
        elif isinstance(node, ast.Import):
            modules |= {a.asname or a.name.split(".")[0] for a in node.names if a.name.startswith("sketchfit")}
    for node in ast.walk(tree):
        if (isinstance(node, ast.Attribute) and node.attr.startswith("_") and not node.attr.startswith("__")
                and isinstance(node.value, ast.Name) and node.value.id in modules):
            bad.append(f"line {node.lineno}: {node.value.id}.{node.attr}")
    assert not bad, "\n".join(bad)


def test_the_checks_catch_what_they_are_for():
    """The walker resolves relative imports and sees an upward and a private import (a made-up
    module of core/), and lets the same imports pass where they belong."""
    src = "from ..fitting.fitter import Fitter\nfrom ..formats.jsonio import _no_duplicates\nfrom . import pose\n"
    found = imports(src, "sketchfit.core.probe")
    assert [m for _, m, _ in found] == ["sketchfit.fitting.fitter", "sketchfit.formats.jsonio", "sketchfit.core"]
    assert len(upward_imports("sketchfit.core.probe", found)) == 2  # fitting and formats come after core
    assert "_no_duplicates" in private_imports("sketchfit.core.probe", found)[0]
    assert upward_imports("sketchfit.ui.probe", imports(src, "sketchfit.ui.probe")) == []
    assert private_imports("sketchfit.formats.probe", imports(src, "sketchfit.formats.probe")) == []
    assert [m for _, m, _ in imports("from .. import errors\n", "sketchfit.database", True)] == ["sketchfit"]
