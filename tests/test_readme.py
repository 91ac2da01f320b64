"""The README runs as written (issue 23, defect 21): every shell and Python block of README.md,
in order, in a scratch folder laid out like a checkout (``configs/``, ``examples/`` and
``../shared/data`` beside it), with its own cache for the default database. A block preceded
by ``<!-- readme-test: skip: why -->`` is not run (it installs, serves until stopped, needs a
cluster, takes minutes, or is the very command another test runs: the Dask examples); the test
fails if a block that runs fails.
Python blocks run in one interpreter, in order (a later block uses an earlier one's names)."""

from __future__ import annotations

import csv
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import SHARED_DATA

ROOT = Path(__file__).resolve().parents[1]
FENCE = re.compile(r"^```(\w*)\s*$")
SKIP = re.compile(r"<!--\s*readme-test:\s*skip:\s*(.*?)\s*-->")


def readme_blocks(text: str) -> list[tuple[str, str, str | None]]:
    """``(language, code, skip reason or None)`` of each fenced block."""
    out, lines, i = [], text.splitlines(), 0
    while i < len(lines):
        m = FENCE.match(lines[i])
        if not m:
            i += 1
            continue
        before = "\n".join(lines[max(0, i - 2):i])
        skip = SKIP.search(before)
        j = i + 1
        while j < len(lines) and not lines[j].startswith("```"):
            j += 1
        out.append((m.group(1), "\n".join(lines[i + 1:j]), skip.group(1) if skip else None))
        i = j + 1
    return out


def test_the_readme_blocks_are_found_and_the_skipped_ones_say_why():
    blocks = readme_blocks((ROOT / "README.md").read_text(encoding="utf-8"))
    shell = [b for b in blocks if b[0] in ("", "bash", "sh")]
    assert len(shell) >= 8 and any(b[0] == "python" for b in blocks)
    assert all(reason for _, _, reason in blocks if reason is not None)
    assert sum(reason is None for lang, _, reason in shell) >= 3  # inspect, build, synth + fit + score


@pytest.mark.slow
@pytest.mark.skipif(not SHARED_DATA.is_dir(), reason="the README's examples read ../shared/data beside the checkout")
def test_every_readme_command_runs_as_written(tmp_path):
    work = tmp_path / "checkout"
    work.mkdir()
    for name in ("configs", "examples"):
        (work / name).symlink_to(ROOT / name)
    (tmp_path / "shared").symlink_to(SHARED_DATA.parent)
    env = dict(os.environ, SKETCHFIT_CACHE=str(tmp_path / "cache"),
               PATH=str(Path(sys.executable).parent) + os.pathsep + os.environ.get("PATH", ""),
               PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    env.pop("OMP_NUM_THREADS", None)
    blocks = readme_blocks((ROOT / "README.md").read_text(encoding="utf-8"))
    python = []
    for lang, code, skip in blocks:
        if skip is not None or lang not in ("", "bash", "sh", "python"):
            continue
        if lang == "python":
            python.append(code)
            continue
        r = subprocess.run(["bash", "-euo", "pipefail", "-c", code], cwd=work, env=env, capture_output=True,
                           text=True, timeout=600)
        assert r.returncode == 0, f"README block failed:\n{code}\n--- stderr:\n{r.stderr[-3000:]}"
    r = subprocess.run([sys.executable, "-c", "\n\n".join(python)], cwd=work, env=env, capture_output=True,
                       text=True, timeout=600)
    assert r.returncode == 0, f"README Python blocks failed:\n{r.stderr[-3000:]}"
    # what the blocks say they make is there
    for f in ("131_01.png", "shared.npz", "scores.csv", "results/summary.csv"):
        assert (work / f).is_file(), f
    with open(work / "results" / "summary.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 8 and {row["status"] for row in rows} == {"ok"}
