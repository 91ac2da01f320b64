"""No import cycle in the package, counting the imports inside functions too.

``test_layout`` checks that imports flow down the pipeline between folders; inside a folder
two modules could still import each other, the cycle hidden by moving one import into a
function (``fitting/batch.py`` and ``fitting/dask_fit.py`` did, over worker helpers that now
live in ``fitting/worker.py``). Here every import, at any depth of the code, is an edge.
"""

from __future__ import annotations

from test_layout import file_imports, imports, module_name, package_files


def import_graph(found: dict[str, list[tuple[int, str, list[str]]]]) -> dict[str, set[str]]:
    """Module -> the package modules it imports (``found``: module -> its imports, as
    :func:`test_layout.imports` gives them). ``from pkg import name`` is an edge to the module
    ``pkg.name`` where there is one, else to ``pkg``; an import of one's own enclosing package
    is no edge (it is being imported already when its modules run)."""
    graph: dict[str, set[str]] = {}
    for me, imps in found.items():
        edges = set()
        for _, mod, names in imps:
            subs = {f"{mod}.{n}" for n in names} & found.keys()
            edges |= subs
            if mod in found and not me.startswith(mod + ".") and len(subs) < max(1, len(names)):
                edges.add(mod)
        edges.discard(me)
        graph[me] = edges
    return graph


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan's algorithm, without
    recursion)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    out = []
    for root in sorted(graph):
        if root in index:
            continue
        work = [(root, iter(sorted(graph[root])))]
        index[root] = low[root] = len(index)
        stack.append(root)
        on_stack.add(root)
        while work:
            v, it = work[-1]
            w = next(it, None)
            if w is not None:
                if w not in index:
                    index[w] = low[w] = len(index)
                    stack.append(w)
                    on_stack.add(w)
                    work.append((w, iter(sorted(graph.get(w, ())))))
                elif w in on_stack:
                    low[v] = min(low[v], index[w])
                continue
            work.pop()
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[v])
            if low[v] == index[v]:
                comp = []
                while True:
                    w = stack.pop()
                    on_stack.discard(w)
                    comp.append(w)
                    if w == v:
                        break
                if len(comp) > 1:
                    out.append(sorted(comp))
    return out


def test_no_module_imports_itself_through_others():
    found = {module_name(p): file_imports(p) for p in package_files()}
    assert len(found) > 50
    loops = cycles(import_graph(found))
    assert not loops, "import cycles: " + "; ".join(" <-> ".join(c) for c in loops)


def test_the_cycle_check_sees_a_cycle_hidden_in_a_function():
    """A made-up folder: ``a`` imports ``b`` at the top, ``b`` imports ``a`` inside a function
    (a cycle); ``c`` imports its own package (no edge) and ``b``."""
    sources = {
        "sketchfit.probe": ("from .a import x\n", True),
        "sketchfit.probe.a": ("from .b import y\n", False),
        "sketchfit.probe.b": ("def f():\n    from .a import x\n    return x\n", False),
        "sketchfit.probe.c": ("from . import b\nfrom sketchfit.probe import a\n", False),
    }
    found = {m: imports(src, m, pkg) for m, (src, pkg) in sources.items()}
    graph = import_graph(found)
    assert graph["sketchfit.probe.c"] == {"sketchfit.probe.a", "sketchfit.probe.b"}
    assert cycles(graph) == [["sketchfit.probe.a", "sketchfit.probe.b"]]
    found["sketchfit.probe.b"] = imports("def f():\n    return 1\n", "sketchfit.probe.b")
    assert cycles(import_graph(found)) == []
