"""Shared fixtures: the real mocap clips in ../shared/data (skipped when absent)."""

from __future__ import annotations

from pathlib import Path

import pytest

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
