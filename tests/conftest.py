"""Shared fixtures: the real mocap clips in ../shared/data (skipped when absent), and a
small real database (built once per test session) with a way to draw its entries."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from sketchfit.core import skeleton as sk
from sketchfit.database.build import build_database
from sketchfit.database.config import DatabaseConfig, LSHConfig, ViewConfig
from sketchfit.database.selection import SelectionConfig
from sketchfit.render.frames import CanvasFrame

SHARED_DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data"

SHARED_CLIPS = {
    "131_01": "cmu_bvh/131_01.bvh",
    "131_02": "cmu_bvh/131_02.bvh",
    "lambada": "cmu_asf_amc/lambada.amc",
    "pirouette": "cmu_asf_amc/pirouette.amc",
    "endorphin_walk": "asf_amc_endorphin/walking.amc",
}


def shared_path(rel: str) -> Path:
    """A file of ../shared/data, or skip the test with the reason."""
    p = SHARED_DATA / rel
    if not p.is_file():
        pytest.skip(f"shared test data not available: {p} (the ../shared folder beside the checkout)")
    return p


@pytest.fixture(scope="session")
def shared_data() -> Path:
    if not SHARED_DATA.is_dir():
        pytest.skip(f"shared test data not available: {SHARED_DATA}")
    return SHARED_DATA


#: a small real database: the default clips, coarser selection, 6 yaws, no LSH (~5k entries)
SMALL = DatabaseConfig(selection=SelectionConfig(threshold_m2=0.006), views=ViewConfig(yaws=6, pitches=(0.0,)),
                       lsh=LSHConfig(enabled=False))


@pytest.fixture(scope="session")
def small_db():
    """The session's one database (:data:`SMALL`), built once and shared by every module that
    needs no special one (tests take it as ``db`` or ``small_db``; nothing may change it)."""
    return build_database(SMALL)


#: :data:`SMALL` with an LSH index (the LSH sessions' tests)
SMALL_LSH = DatabaseConfig(selection=SMALL.selection, views=SMALL.views, lsh=LSHConfig(enabled=True, k=8, L=16, U=2.0))


@pytest.fixture(scope="session")
def lsh_db():
    """:data:`SMALL_LSH`, built once for the session."""
    return build_database(SMALL_LSH)


@pytest.fixture(scope="session")
def db(small_db):
    """:func:`small_db`, under the name the modules' tests use; torch's one-time warm-up done
    (as the app does at its start), so that no timed call pays it."""
    from sketchfit.refine import warm_up

    warm_up()
    return small_db


@pytest.fixture(scope="session")
def db_file(small_db, tmp_path_factory) -> str:
    """:func:`small_db` saved once, for the command line, spawned fitting processes and the app."""
    from sketchfit.database.store import save_database

    return str(save_database(small_db, tmp_path_factory.mktemp("db") / "small.npz"))


def run_measured(tmp_path, text: str, *args: str, timeout: float = 600) -> dict:
    """Run the Python script ``text`` in a fresh interpreter (one torch thread, this checkout
    importable; its first argument the tests folder, then ``args``) and return the JSON object
    it prints last: the fuzz tests measure their own peak memory there, apart from pytest's."""
    import json
    import os
    import subprocess
    import sys

    root = Path(__file__).resolve().parents[1]
    env = dict(os.environ, OMP_NUM_THREADS="1", PYTHONPATH=str(root) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    script = tmp_path / "measured.py"
    script.write_text(text)
    r = subprocess.run([sys.executable, str(script), str(root / "tests"), *args], env=env, capture_output=True,
                       text=True, timeout=timeout)
    assert r.returncode == 0, r.stderr[-3000:]  # an undocumented exception escapes as a traceback
    out = json.loads(r.stdout.strip().splitlines()[-1])
    print(out)
    return out


def score_tol(db) -> float:
    """How far two float32 computations of the same retrieval score may differ: the sums behind
    a score (dot products of D terms, a few parts) rounded in another order (another kernel,
    another CPU's vector width, a pruned pass) differ by at most about D * 2^-24 of its size
    (scores are at most about 2). A bound from float32 rounding, not from one machine."""
    return 2.0 * db.descriptors.shape[-1] * 2.0 ** -24


def draw_entry(db, e: int, scale: float = 1.0, offset: tuple[float, float] = (0.0, 0.0)) -> list[torch.Tensor]:
    """Entry e's stick figure as 7 mouse-like canvas strokes, in the fixed order (pelvis at 360 + offset)."""
    px = CanvasFrame(centre_px=(360.0 + offset[0], 360.0 + offset[1]), scale=scale, image=db.frame).place(db.entry_pixels(e)[0])
    strokes = []
    for _, chain in sk.PARTS:
        pts = px[[sk.JOINT_INDEX[j] for j in chain]]
        t = torch.linspace(0, 1, 15, dtype=pts.dtype)[:-1, None]
        strokes.append(torch.cat([pts[i] + (pts[i + 1] - pts[i]) * t for i in range(len(pts) - 1)] + [pts[-1:]]))
    return strokes


def figure(db, e: int, scale: float = 1.2, offset=(0.0, 0.0)) -> list[np.ndarray]:
    """Entry e's seven part polylines on the 720 px canvas (joints only).

    Entries are sorted by projected trunk length: ``e`` counts from the middle of the
    database, so that every figure has a trunk of a usual size to draw.
    """
    e = db.num_entries // 2 + e
    px = CanvasFrame(scale=scale, image=db.frame).place(db.entry_pixels(e)[0].numpy()) + np.asarray(offset)
    return [px[[sk.JOINT_INDEX[c] for c in chain]] for _, chain in sk.PARTS]


def densify(pts: np.ndarray, n: int = 8) -> np.ndarray:
    t = np.linspace(0, 1, n, endpoint=False)[:, None]
    return np.concatenate([a + (b - a) * t for a, b in zip(pts[:-1], pts[1:])] + [pts[-1:]])
