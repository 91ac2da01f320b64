"""Lines per module and the longest functions and classes of the package (counted with ``ast``).

    python scripts/code_sizes.py [--top 10] [--package sketchfit]

Prints Markdown: one row per module (lines, functions, classes, longest function and class),
then the ``--top`` longest functions and classes of the whole package.
"""

from __future__ import annotations

import argparse
import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def spans(tree: ast.AST) -> tuple[list[tuple[str, int]], list[tuple[str, int]]]:
    """``(name, lines)`` of every function (methods as ``Class.method``) and every class."""
    funcs, classes = [], []

    def walk(node: ast.AST, prefix: str = "") -> None:
        for c in ast.iter_child_nodes(node):
            if isinstance(c, ast.ClassDef):
                classes.append((prefix + c.name, c.end_lineno - c.lineno + 1))
                walk(c, prefix + c.name + ".")
            elif isinstance(c, (ast.FunctionDef, ast.AsyncFunctionDef)):
                funcs.append((prefix + c.name, c.end_lineno - c.lineno + 1))
                walk(c, prefix + c.name + ".")

    walk(tree)
    return funcs, classes


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--top", type=int, default=10)
    ap.add_argument("--package", default=str(ROOT / "sketchfit"))
    args = ap.parse_args()
    pkg = Path(args.package)
    rows, all_f, all_c = [], [], []
    for p in sorted(pkg.rglob("*.py")):
        text = p.read_text(encoding="utf-8")
        f, c = spans(ast.parse(text))
        name = str(p.relative_to(pkg.parent))
        all_f += [(n, k, name) for n, k in f]
        all_c += [(n, k, name) for n, k in c]
        lf = max(f, key=lambda t: t[1]) if f else ("-", 0)
        lc = max(c, key=lambda t: t[1]) if c else ("-", 0)
        rows.append((name, len(text.splitlines()), len(f), len(c), lf, lc))
    total = sum(r[1] for r in rows)
    print(f"{len(rows)} modules, {total} lines; over 400 lines: {sum(r[1] > 400 for r in rows)}; "
          f"classes over 200 lines: {sum(k > 200 for _, k, _ in all_c)}\n")
    print("| module | lines | functions | classes | longest function | longest class |")
    print("|---|---:|---:|---:|---|---|")
    for name, n, nf, nc, lf, lc in rows:
        print(f"| {name} | {n} | {nf} | {nc} | {lf[0]} ({lf[1]}) | {lc[0]} ({lc[1]}) |")
    for what, items in (("functions", all_f), ("classes", all_c)):
        print(f"\nThe {args.top} longest {what}:\n")
        print("| name | lines | module |")
        print("|---|---:|---|")
        for n, k, m in sorted(items, key=lambda t: -t[1])[: args.top]:
            print(f"| {n} | {k} | {m} |")


if __name__ == "__main__":
    main()
