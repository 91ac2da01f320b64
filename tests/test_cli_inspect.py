"""`sketchfit inspect`: the summary, the contact sheet, and one-line errors with exit 2."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
from conftest import SHARED_CLIPS, shared_path
from PIL import Image

from sketchfit.cli import main
from sketchfit.mocap.deepmimic import default_clip_paths
from sketchfit.mocap.load import load_motion
from sketchfit.mocap.retarget import retarget
from sketchfit.render.sheet import contact_sheet


def test_inspect_prints_the_summary(capsys):
    walk = default_clip_paths()[0]
    assert main(["inspect", str(walk)]) == 0
    out = capsys.readouterr().out
    for needle in ("format:    deepmimic", "frames:    39 at 30.00 fps", "map:       deepmimic",
                   "pelvis      <- root", "retarget:  bone-direction error mean 0.00 deg"):
        assert needle in out, out


def test_inspect_lists_mapped_and_unmapped_joints(capsys):
    path = shared_path(SHARED_CLIPS["131_01"])
    assert main(["inspect", str(path)]) == 0
    out = capsys.readouterr().out
    assert "units:     cmu" in out and "994 at 120.00 fps" in out
    assert "pelvis      <- mean(LeftHip, RightHip)" in out
    unmapped = next(line for line in out.splitlines() if line.startswith("unmapped:"))
    assert "LeftToe" in unmapped and "LeftKnee" not in unmapped


def test_contact_sheet_shows_left_on_the_image_right(tmp_path):
    """Front row: the character faces the viewer, so its left (blue) is right of its right (red)."""
    cm = retarget(load_motion(default_clip_paths()[0]))
    out = contact_sheet(cm, tmp_path / "sheet.png", count=3, cell_px=200)
    img = np.asarray(Image.open(out).convert("RGB")).astype(int)
    assert img.shape == (2 * 200 + 28 + 22, 3 * 200, 3)
    front = img[28:228, :200]
    r, g, b = front[..., 0], front[..., 1], front[..., 2]
    blue = np.argwhere((b > 180) & (r < 80))
    red = np.argwhere((r > 180) & (b < 80))
    assert len(blue) > 50 and len(red) > 50
    assert blue[:, 1].mean() > red[:, 1].mean() + 10
    # upright: the head circle (black) is above the feet
    dark = np.argwhere((r < 60) & (g < 60) & (b < 60))
    assert dark[:, 0].min() < blue[:, 0].max() - 100


def test_inspect_writes_a_sheet_for_each_format(tmp_path):
    for name, path in (("dm", default_clip_paths()[8]), ("bvh", shared_path(SHARED_CLIPS["131_02"])),
                       ("amc", shared_path(SHARED_CLIPS["pirouette"]))):
        out = tmp_path / f"{name}.png"
        assert main(["inspect", str(path), "--sheet", str(out), "--frames", "4"]) == 0
        assert Image.open(out).size == (4 * 220, 2 * 220 + 50)


@pytest.mark.slow
def test_missing_file_is_one_line_and_exit_2(tmp_path):
    res = subprocess.run([sys.executable, "-m", "sketchfit.cli", "inspect", str(tmp_path / "nope.bvh")],
                         capture_output=True, text=True)
    assert res.returncode == 2
    assert res.stdout == ""
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and "nope.bvh" in lines[0] and "no such file" in lines[0]
    assert "Traceback" not in res.stderr


def test_bad_bvh_is_one_line_with_the_line_number(tmp_path, capsys):
    bad = tmp_path / "bad.bvh"
    bad.write_text("HIERARCHY\nROOT Hips\n{\n  OFFSET 0 0 zero\n")
    assert main(["inspect", str(bad)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and f"{bad}:4:" in err


def test_usage_error_exits_2(capsys):
    try:
        main(["inspect"])
    except SystemExit as e:
        assert e.code == 2
    else:  # pragma: no cover
        raise AssertionError("argparse should exit")
