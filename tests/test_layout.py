"""The package's layout: imports flow one way down the pipeline, and no private name crosses a folder.

The folders, in pipeline order (``sketchfit/__init__.py`` says the same): a module may import
from its own folder and from folders before it, never from one after it; ``_private`` names
(and ``_private`` modules) stay inside their folder; scripts and the app use public names only.
"""

from __future__ import annotations

import ast
import re
from pathlib import Path

import pytest

import sketchfit

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "sketchfit"
#: the folders (and top-level modules) in pipeline order; the base modules first
LAYERS = ("errors", "config", "progress", "cluster", "threads", "plugins", "core", "formats", "mocap", "render", "rig", "descriptor", "database", "retrieval",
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


#: the letters the package glossary must define (the shapes of the pipeline's main tensors)
GLOSSARY_LETTERS = ("B", "T", "J", "K", "S", "n", "N", "V", "G", "H", "W", "M", "A", "D", "P", "Q", "C", "L", "k")
_LETTER = re.compile(r"[A-Za-z]")


def glossary(doc: str) -> dict[str, list[str]]:
    """The glossary table of a docstring (the ``====`` table after the line starting "Glossary"):
    each letter of a row's first cell (``B``, ``H x W``, ``L, k``), and each ``X = ...`` the
    meanings define (``D = M A``), with the rows that define it. A letter with two rows has two meanings."""
    lines = doc.splitlines()
    start = next((i for i, line in enumerate(lines) if line.startswith("Glossary")), None)
    if start is None:
        return {}
    rules = [i for i in range(start, len(lines)) if re.fullmatch(r"=+ +=+", lines[i].strip())]
    if len(rules) < 2:
        return {}
    out: dict[str, list[str]] = {}
    for row in lines[rules[0] + 1:rules[1]]:
        m = re.fullmatch(r"``([^`]+)``\s+(.+)", row.strip())
        assert m, f"a glossary row that is not ``letters`` meaning: {row!r}"
        cell, meaning = m.groups()
        for letter in re.split(r"\s*(?:,|\bx\b)\s*", cell.strip()):
            out.setdefault(letter, []).append(row.strip())
        for letter in re.findall(r"``([A-Za-z]) = [^`]+``", meaning):
            out.setdefault(letter, []).append(row.strip())
    return out


def glossary_problems(doc: str, letters=GLOSSARY_LETTERS) -> list[str]:
    """What breaks the glossary rule in the package docstring ``doc``: a letter without a row
    of the table (prose such as "GLB" or "3D" defines nothing), or one with two meanings."""
    table = glossary(doc)
    bad = [f"{x!r}: not in the glossary table" for x in letters if x not in table]
    bad += [f"{x!r}: {len(rows)} meanings: {rows}" for x, rows in table.items() if len(rows) > 1]
    bad += [f"{x!r}: not one letter" for x in table if not _LETTER.fullmatch(x)]
    return bad


def test_the_package_docstring_gives_the_layers_and_the_glossary():
    doc = sketchfit.__doc__ or ""
    for layer in LAYERS:
        assert f"``{layer}" in doc, layer
    assert not glossary_problems(doc), "\n".join(glossary_problems(doc))


_TABLE = """Glossary of the letters, one meaning each:

==========  ======================
``B``       batch
``H x W``   image height and width
``M x A``   ARP bins; ``D = M A``
==========  ======================
"""


@pytest.mark.parametrize("doc,problem", [
    # the letters only in prose (the old check passed on "GLB ", "3D ", "ARP "): not defined
    (_TABLE.replace("``B``       batch", "``T``       frames") + "\nthe GLB mannequin, 3D poses, the ARP descriptor\n",
     "'B': not in the glossary table"),
    (_TABLE.replace("; ``D = M A``", "") + "\nD = M A, in prose\n", "'D': not in the glossary table"),
    (_TABLE.replace("``B``       batch", "``B``       batch\n``B``       bones"), "'B': 2 meanings"),
    (_TABLE.replace("``B``       batch", "``H``       heads"), "'H': 2 meanings"),
    ("B batch, D descriptor length (no table)\n", "'B': not in the glossary table"),
], ids=["prose-only", "inline-definition-gone", "two-rows", "in-a-shape-row-too", "no-table"])
def test_the_glossary_check_fails_on_a_broken_glossary(doc, problem):
    assert any(p.startswith(problem) for p in glossary_problems(doc, ("B", "H", "W", "M", "A", "D"))), \
        glossary_problems(doc, ("B", "H", "W", "M", "A", "D"))
    assert glossary_problems(_TABLE, ("B", "H", "W", "M", "A", "D")) == []  # the intact table passes


#: ``(B, 16, 3)`` in a docstring: a shape where it holds an upper-case letter or a number
#: (``(x, y)``, ``(a, b, c)`` are values, not shapes)
_SHAPE = re.compile(r"``\(([^()`]*)\)``")


def shape_letters(source: str) -> list[tuple[int, str, str]]:
    """``(line, letter, where)`` of each letter in the shapes of ``source``'s docstrings and in
    their local ``Glossary:`` lines (``Glossary: E entries, J = 16 joints.``)."""
    out = []
    for node in ast.walk(ast.parse(source)):
        if not isinstance(node, (ast.Module, ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef)):
            continue
        doc = ast.get_docstring(node, clean=False)
        if not doc:
            continue
        line = node.body[0].lineno
        for m in _SHAPE.finditer(doc):
            cells = [c.strip() for c in m.group(1).split(",") if c.strip()]
            if all(re.fullmatch(r"[A-Za-z]|\d+", c) for c in cells) and any(re.fullmatch(r"[A-Z]|\d+", c) for c in cells):
                out += [(line, c, m.group(0)) for c in cells if _LETTER.fullmatch(c)]
        for m in re.finditer(r"^\s*Glossary: (.+?)(?:\n\s*\n|\Z)", doc, re.M | re.S):
            depth, item, items = 0, "", []
            for ch in " ".join(m.group(1).split()).rstrip("."):
                depth += (ch == "(") - (ch == ")")
                if ch == "," and depth == 0:
                    items.append(item.strip())
                    item = ""
                else:
                    item += ch
            items.append(item.strip())
            out += [(line, i.split()[0], f"Glossary: {i}") for i in items if _LETTER.fullmatch(i.split()[0])]
    return out


def foreign_letters(source: str, table: dict[str, list[str]]) -> list[str]:
    return [f"docstring at line {line}: {letter!r} in {where} is not in the package glossary"
            for line, letter, where in shape_letters(source) if letter not in table]


@pytest.mark.parametrize("path", package_files(), ids=lambda p: str(p.relative_to(PACKAGE)))
def test_docstring_shapes_use_the_glossary_letters(path):
    bad = foreign_letters(path.read_text(encoding="utf-8"), glossary(sketchfit.__doc__ or ""))
    assert not bad, "\n".join(bad)


def test_the_shape_check_sees_a_letter_the_glossary_lacks():
    table = glossary(sketchfit.__doc__ or "")
    src = '''"""Module.

Glossary: P entries, Z zones (per entry), J = 16 joints.
"""

def f(x):
    """Poses ``(B, 16, 3)`` -> ``(B, Z)``; a point ``(x, y)``, values ``(a, b, c)``."""
'''
    bad = foreign_letters(src, table)
    assert len(bad) == 2 and all("'Z'" in b for b in bad), bad  # the shape and the local glossary
    assert foreign_letters(src.replace("Z", "K"), table) == []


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
