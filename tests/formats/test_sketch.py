"""The sketch file contract (DESIGN.md, "Sketch file"): records, reading, writing, edits.

Every broken file is one defect put into :func:`base_doc`, a valid 7-stroke sketch;
:func:`test_base_doc_is_valid` checks the base, so each failure below is caused by the
defect the test puts in.
"""

from __future__ import annotations

import json
import math
import os
import warnings
from pathlib import Path

import numpy as np
import pytest
import torch

from sketchfit.core.skeleton import PART_MIRROR, PART_NAMES
from sketchfit.descriptor.softbin import check_polyline
from sketchfit.errors import FormatError, SketchfitError
from sketchfit.formats.sketch import MAX_FILE_BYTES, MAX_POINTS_PER_STROKE, Sketch, Stroke
from sketchfit.formats.sketchfile import dumps_sketch, load_sketch, parse_sketch, save_sketch

# --------------------------------------------------------------------------- base sketches


def stroke_points(k: int, n: int = 8) -> list[list[float]]:
    """n points of stroke k: a line from (100 + 50k, 100) down and to the right, on a 1/4 px grid."""
    return [[100.0 + 50.0 * k + 2.25 * i, 100.0 + 10.5 * i] for i in range(n)]


def base_doc(n_strokes: int = 7) -> dict:
    return {
        "canvas": {"width": 720, "height": 720},
        "strokes": [{"part": PART_NAMES[k], "points": stroke_points(k)} for k in range(n_strokes)],
        "category": "walk",
    }


def base_sketch(n_strokes: int = 7, width: int = 720, height: int = 720) -> Sketch:
    return Sketch(width, height, tuple(Stroke(PART_NAMES[k], stroke_points(k)) for k in range(n_strokes)), "walk")


def write_doc(tmp_path: Path, doc, name: str = "walk_03.json") -> Path:
    p = tmp_path / name
    p.write_text(doc if isinstance(doc, str) else json.dumps(doc), encoding="utf-8")
    return p


def load_error(tmp_path: Path, doc, name: str = "walk_03.json") -> str:
    p = write_doc(tmp_path, doc, name)
    with pytest.raises(FormatError) as info:
        load_sketch(p)
    msg = str(info.value)
    assert msg.startswith(f"{p}: "), msg  # every error names the file first
    return msg[len(str(p)) + 2:]


def test_base_doc_is_valid(tmp_path):
    sk = load_sketch(write_doc(tmp_path, base_doc()))
    assert sk == base_sketch()
    assert sk.parts == PART_NAMES and sk.category == "walk" and not sk.free_order
    assert sk.strokes[3].points.shape == (8, 2) and sk.strokes[3].points.dtype == np.float64
    assert sk.strokes[3].points[2].tolist() == [254.5, 121.0]  # 100 + 150 + 4.5, 100 + 21


# --------------------------------------------------------------------------- round trip and atomic save


def test_round_trip_exact(tmp_path):
    awkward = [[0.1, 1.0 / 3.0], [-0.0, 719.9999999999999], [1e-300, 2.0 ** -40], [-720.0, 960.0]]
    sk = Sketch(720, 480, (Stroke("trunk", awkward), Stroke("shoulder_l", [[1, 2], [3, 4]])), None)
    p = tmp_path / "s.json"
    save_sketch(sk, p)
    back = load_sketch(p)
    assert back == sk
    assert back.strokes[0].points.tobytes() == sk.strokes[0].points.tobytes()  # bit-exact, -0.0 included
    text = p.read_text()
    assert "category" not in text and "order" not in text  # DESIGN's format exactly for fixed order
    save_sketch(back, p)
    assert p.read_text() == text  # save . load . save is byte-stable
    assert json.loads(text) == sk.to_dict()


def test_round_trip_free_order_and_ints(tmp_path):
    sk = Sketch(300, 200, (Stroke("leg_r", [[1, 2], [3, 4]]), Stroke(None, [[5, 6], [7, 8]]),
                           Stroke("trunk", [[9, 9], [9, 10]])), "jump", free_order=True)
    p = tmp_path / "free.json"
    save_sketch(sk, p)
    doc = json.loads(p.read_text())
    assert doc["order"] == "free" and doc["strokes"][1]["part"] is None
    assert load_sketch(p) == sk
    # integers in a file read as float64
    doc = {"canvas": {"width": 10, "height": 10}, "strokes": [{"part": "trunk", "points": [[1, 2], [3, 4]]}]}
    q = write_doc(tmp_path, doc)
    assert load_sketch(q).strokes[0].points.dtype == np.float64


def test_save_accepts_a_valid_dict(tmp_path):
    p = tmp_path / "d.json"
    save_sketch(base_doc(3), p)
    assert load_sketch(p) == base_sketch(3)


def test_save_replaces_and_leaves_no_temp_files(tmp_path):
    p = tmp_path / "s.json"
    save_sketch(base_sketch(2), p)
    save_sketch(base_sketch(5), p)
    assert sorted(os.listdir(tmp_path)) == ["s.json"]
    assert load_sketch(p) == base_sketch(5)


def test_invalid_dict_does_not_clobber(tmp_path):
    p = tmp_path / "s.json"
    save_sketch(base_sketch(2), p)
    before = p.read_bytes()
    bad = base_doc(2)
    bad["strokes"][1]["part"] = "arm_l"
    with pytest.raises(FormatError, match=r"s\.json: strokes\[1\]\.part: expected 'shoulder_l'"):
        save_sketch(bad, p)
    assert p.read_bytes() == before
    assert sorted(os.listdir(tmp_path)) == ["s.json"]


def test_failed_replace_keeps_old_file_and_removes_temp(tmp_path, monkeypatch):
    p = tmp_path / "s.json"
    save_sketch(base_sketch(2), p)
    before = p.read_bytes()

    def broken_replace(src, dst):
        raise PermissionError(13, "Permission denied")

    monkeypatch.setattr(os, "replace", broken_replace)  # the atomic writer renames through os.replace
    with pytest.raises(FormatError, match=r"s\.json: cannot write: Permission denied"):
        save_sketch(base_sketch(7), p)
    assert p.read_bytes() == before
    assert sorted(os.listdir(tmp_path)) == ["s.json"]


def test_save_into_missing_folder(tmp_path):
    with pytest.raises(FormatError, match="cannot write"):
        save_sketch(base_sketch(1), tmp_path / "nope" / "s.json")


# --------------------------------------------------------------------------- file errors, each with its key path


def _set(path: str, value):
    """A mutation of the base doc: set ``a.b[2].c`` (or delete it when value is ``_DEL``)."""
    def apply(doc):
        parts = path.replace("]", "").replace("[", ".").split(".")
        obj = doc
        for k in parts[:-1]:
            obj = obj[int(k)] if isinstance(obj, list) else obj[k]
        last = parts[-1]
        last = int(last) if isinstance(obj, list) else last
        if value is _DEL:
            del obj[last]
        else:
            obj[last] = value
        return doc
    return apply


_DEL = object()

ERROR_CASES = [
    # (mutation, expected message after the file name)
    (_set("strokes[2].points[5][0]", math.nan), "strokes[2].points[5]: NaN is not a finite coordinate"),
    (_set("strokes[2].points[5][1]", math.inf), "strokes[2].points[5]: Infinity is not a finite coordinate"),
    (_set("strokes[0].points[0][1]", -math.inf), "strokes[0].points[0]: -Infinity is not a finite coordinate"),
    (_set("strokes[1].points[1][0]", 10 ** 400), "strokes[1].points[1]: 10000000... (401 digits) is not a finite"),
    (_set("strokes[1].part", "arm_l"),
     "strokes[1].part: expected 'shoulder_l' (strokes come in the fixed order trunk, shoulder_l, shoulder_r, "
     "arm_l, arm_r, leg_l, leg_r), got 'arm_l'"),
    (_set("strokes[0].part", None), "strokes[0].part: expected 'trunk' (strokes come in the fixed order"),
    (_set("strokes[4].part", "arm_left"), "strokes[4].part: unknown part 'arm_left'; parts are trunk, shoulder_l"),
    (_set("strokes[4].part", "?"), "strokes[4].part: unknown part '?' (write null for a part to be inferred later)"),
    (_set("strokes[4].part", 3), "strokes[4].part: expected a part name or null, got 3"),
    (_set("canvas", _DEL), "missing key 'canvas'"),
    (_set("strokes", _DEL), "missing key 'strokes'"),
    (_set("canvas.height", _DEL), "canvas: missing key 'height'"),
    (_set("strokes[3].points", _DEL), "strokes[3]: missing key 'points'"),
    (_set("strokes[3].part", _DEL), "strokes[3]: missing key 'part'"),
    (_set("canvas", [720, 720]), "canvas: expected an object, got a list of 2"),
    (_set("canvas.width", "720"), "canvas.width: expected a whole number of pixels, got the string '720'"),
    (_set("canvas.width", 720.0), "canvas.width: expected a whole number of pixels, got 720.0"),
    (_set("canvas.width", True), "canvas.width: expected a whole number of pixels, got true"),
    (_set("canvas.height", 0), "canvas.height: canvas size must lie in 1 .. 10000 px, got 0"),
    (_set("canvas.height", 10_001), "canvas.height: canvas size must lie in 1 .. 10000 px, got 10001"),
    (_set("canvas.depth", 3), "canvas: unknown key 'depth' (allowed: width, height)"),
    (_set("strokes[2].pressure", [1.0]), "strokes[2]: unknown key 'pressure' (allowed: part, points)"),
    (_set("strokes", {"trunk": []}), "strokes: expected a list of strokes, got an object"),
    (_set("strokes", []), "strokes: a sketch holds 1 to 7 strokes (one per part), got none"),
    (_set("strokes[6]", "leg_r"), "strokes[6]: expected an object, got the string 'leg_r'"),
    (_set("strokes[6].points", "M 0 0 L 1 1"), "strokes[6].points: expected a list of [x, y] pairs, got the string"),
    (_set("strokes[6].points[2]", 5.0), "strokes[6].points[2]: expected an [x, y] pair, got 5.0"),
    (_set("strokes[6].points[2]", [1.0, 2.0, 3.0]), "strokes[6].points[2]: expected an [x, y] pair, got 3 values"),
    (_set("strokes[6].points[3][1]", "3"), "strokes[6].points[3][1]: expected a number, got the string '3'"),
    (_set("strokes[6].points[3][0]", True), "strokes[6].points[3][0]: expected a number, got true"),
    (_set("strokes[6].points[3][0]", None), "strokes[6].points[3][0]: expected a number, got null"),
    (_set("strokes[5].points", [[1.0, 2.0]]), "strokes[5].points: a stroke needs at least 2 points, got 1"),
    (_set("strokes[5].points", []), "strokes[5].points: a stroke needs at least 2 points, got 0"),
    (_set("strokes[5].points[7]", [-721.0, 10.0]),
     "strokes[5].points[7]: (-721, 10) lies more than a canvas size outside the 720x720 canvas"),
    (_set("strokes[5].points[7]", [10.0, 1440.5]), "strokes[5].points[7]: (10, 1440.5) lies more than a canvas size"),
    (_set("category", 7), "category: expected a non-empty string, got 7"),
    (_set("category", " "), "category: expected a non-empty string, got the string ' '"),
    (_set("order", "any"), "order: expected 'fixed' or 'free', got the string 'any'"),
]


@pytest.mark.parametrize("mutate, expected", ERROR_CASES, ids=[e for _, e in ERROR_CASES])
def test_file_errors(tmp_path, mutate, expected):
    msg = load_error(tmp_path, mutate(base_doc()))
    assert msg.startswith(expected), msg


def test_error_attributes(tmp_path):
    doc = _set("strokes[2].points[5][0]", math.nan)(base_doc())
    with pytest.raises(FormatError) as info:
        load_sketch(write_doc(tmp_path, doc))
    e = info.value
    assert isinstance(e, SketchfitError)
    assert e.path.endswith("walk_03.json") and e.key == "strokes[2].points[5]"
    assert e.reason == "NaN is not a finite coordinate"


def test_more_than_seven_strokes(tmp_path):
    doc = base_doc()
    doc["strokes"].append({"part": "trunk", "points": stroke_points(0)})
    assert load_error(tmp_path, doc) == "strokes: a sketch holds 1 to 7 strokes (one per part), got 8"


def test_too_many_points(tmp_path):
    doc = base_doc(1)
    doc["strokes"][0]["points"] = [[1.0, 1.0]] * (MAX_POINTS_PER_STROKE + 1)
    assert load_error(tmp_path, doc).startswith(
        f"strokes[0].points: {MAX_POINTS_PER_STROKE + 1} points in one stroke; at most {MAX_POINTS_PER_STROKE}")


def test_unknown_top_level_keys_are_ignored(tmp_path):
    doc = base_doc(2)
    doc["author"] = "me"
    doc["source_pose"] = {"clip": "walk", "frame": 3}
    p = write_doc(tmp_path, doc)
    assert load_sketch(p) == base_sketch(2)
    save_sketch(load_sketch(p), p)
    assert "author" not in json.loads(p.read_text())  # ignored, so not kept


def test_null_category_reads_as_absent(tmp_path):
    assert load_sketch(write_doc(tmp_path, _set("category", None)(base_doc()))).category is None
    assert load_sketch(write_doc(tmp_path, _set("category", _DEL)(base_doc()))).category is None


@pytest.mark.parametrize("text, expected", [
    ('{\n  "canvas": {"width": 720, "height": 720},\n  "strokes": [\n    {"part" "trunk"}]}',
     "not valid JSON (line 4, column 13): Expecting ':' delimiter"),
    ("", "not valid JSON (line 1, column 1)"),
    ('{"canvas": {"width": 1, "height": 1}, "canvas": {"width": 2, "height": 2}, "strokes": []}',
     "not valid JSON: duplicate key 'canvas'"),
    ("[1, 2]", "expected an object, got a list of 2"),
    ("null", "expected an object, got null"),
    ("[" * 200_000 + "]" * 200_000, "not valid JSON: nested too deeply"),
])
def test_bad_json(tmp_path, text, expected):
    assert load_error(tmp_path, text).startswith(expected)


def test_not_utf8(tmp_path):
    p = tmp_path / "latin1.json"
    p.write_bytes(b'{"category": "d\xe9j\xe0"}')
    with pytest.raises(FormatError, match=r"latin1\.json: not UTF-8 text \(byte 15\)"):
        load_sketch(p)


def test_utf8_bom_accepted(tmp_path):
    p = tmp_path / "bom.json"
    p.write_bytes(b"\xef\xbb\xbf" + json.dumps(base_doc(1)).encode())
    assert load_sketch(p) == base_sketch(1)


def test_large_file_refused_before_parsing(tmp_path):
    p = tmp_path / "huge.json"
    with p.open("wb") as f:
        f.truncate(MAX_FILE_BYTES + 1)  # sparse: no 20 MiB actually written
    with pytest.raises(FormatError, match=r"huge\.json: file of 20\.0 MiB is larger than the 20 MiB"):
        load_sketch(p)


def test_missing_file_and_folder(tmp_path):
    with pytest.raises(FormatError, match=r"nope\.json: no such sketch file"):
        load_sketch(tmp_path / "nope.json")
    with pytest.raises(FormatError, match="is a folder"):
        load_sketch(tmp_path)


def test_parse_sketch_names_its_source():
    doc = _set("strokes[1].part", "arm_l")(base_doc())
    with pytest.raises(FormatError, match=r"^ui upload: strokes\[1\]\.part: expected 'shoulder_l'"):
        parse_sketch(doc, "ui upload")
    with pytest.raises(FormatError, match=r"^strokes\[1\]\.part: "):
        parse_sketch(doc)
    assert parse_sketch(base_doc()) == base_sketch()


# --------------------------------------------------------------------------- records built in code


def test_stroke_record():
    src = np.array([[1.0, 2.0], [3.0, 4.0]])
    s = Stroke("trunk", src)
    src[0, 0] = 99.0
    assert s.points[0, 0] == 1.0  # a copy
    with pytest.raises(ValueError):
        s.points[0, 0] = 5.0  # read-only
    assert s == Stroke("trunk", [[1, 2], [3, 4]]) and hash(s) == hash(Stroke("trunk", [[1, 2], [3, 4]]))
    assert s != Stroke("trunk", [[1, 2], [3, 5]]) and s != Stroke(None, [[1, 2], [3, 4]])
    assert repr(s) == "Stroke(part='trunk', points=<2x2>)"
    assert Stroke("arm_l", torch.tensor([[1.0, 2.0], [3.0, 4.0]])).points.dtype == np.float64


@pytest.mark.parametrize("points, expected", [
    (np.zeros((3, 3)), "points: points must be (N, 2), got shape (3, 3)"),
    ([[1.0, 2.0], [3.0]], "points: points must be a list of [x, y] pairs"),
    ([["a", "b"], ["c", "d"]], "points: points must be numbers, got dtype <U1"),
    (np.zeros((MAX_POINTS_PER_STROKE + 1, 2)), f"points: {MAX_POINTS_PER_STROKE + 1} points in one stroke"),
    ([[0.0, 0.0], [1.0, 1.0], [np.nan, 1.0]], "points[2]: NaN is not a finite coordinate"),
])
def test_stroke_errors(points, expected):
    with pytest.raises(FormatError) as info:
        Stroke("trunk", points)
    assert str(info.value).startswith(expected), str(info.value)


def test_sketch_constructor_errors():
    t = Stroke("trunk", stroke_points(0))
    with pytest.raises(FormatError, match=r"^canvas_width: canvas size must lie in 1 \.\. 10000 px, got -5"):
        Sketch(-5, 720, (t,))
    with pytest.raises(FormatError, match=r"^canvas_height: expected a whole number of pixels, got 720\.5"):
        Sketch(720, 720.5, (t,))
    with pytest.raises(FormatError, match=r"^strokes\[1\]: expected a Stroke, got an object"):
        Sketch(720, 720, (t, {"part": "shoulder_l"}))
    with pytest.raises(FormatError, match=r"^strokes: a sketch holds 1 to 7 strokes .* got none"):
        Sketch(720, 720, ())
    with pytest.raises(FormatError, match=r"^strokes\[0\]\.points\[0\]: \(100, 100\) lies more than"):
        Sketch(40, 40, (t,))  # the stroke fits a 720 canvas, not a 40 px one
    assert Sketch(720, 720, [t]).strokes == (t,)  # a list is stored as a tuple
    assert Sketch(np.int64(720), 720, (t,)).canvas_width == 720


def test_bounds_agree_with_check_polyline():
    w = 720
    edge = [[-w, -w], [2 * w, 2 * w]]
    Sketch(w, w, (Stroke("trunk", edge),))
    check_polyline(torch.tensor(edge, dtype=torch.float64), canvas_px=w)
    beyond = [[-w - 0.01, 0.0], [0.0, 0.0]]
    with pytest.raises(FormatError):
        Sketch(w, w, (Stroke("trunk", beyond),))
    with pytest.raises(ValueError):
        check_polyline(torch.tensor(beyond), canvas_px=w)


def test_non_square_canvas_bounds_per_axis():
    Sketch(100, 400, (Stroke("trunk", [[0.0, 800.0], [200.0, -400.0]]),))  # each axis by its own size
    with pytest.raises(FormatError, match=r"lies more than a canvas size outside the 100x400 canvas "
                                                r"\(x must lie in \[-100, 200\], y in \[-400, 800\]\)"):
        Sketch(100, 400, (Stroke("trunk", [[0.0, 0.0], [201.0, 0.0]]),))


# --------------------------------------------------------------------------- free order


def test_free_order():
    pts = stroke_points(0)
    sk = Sketch(720, 720, (Stroke("leg_l", pts), Stroke(None, pts), Stroke(None, pts), Stroke("trunk", pts)),
                free_order=True)
    assert sk.parts == ("leg_l", None, None, "trunk") and sk.next_part is None
    sk = sk.with_stroke(Stroke("arm_r", pts))
    assert sk.without_last().parts == ("leg_l", None, None, "trunk")
    with pytest.raises(FormatError,
                       match=r"^strokes\[5\]\.part: part 'leg_l' is drawn twice \(first as strokes\[0\]\)"):
        sk.with_stroke(Stroke("leg_l", pts))
    with pytest.raises(FormatError, match=r"got 8"):
        Sketch(720, 720, tuple(Stroke(None, pts) for _ in range(8)), free_order=True)
    with pytest.raises(FormatError, match=r"^part: unknown part '\?' \(write null"):
        Stroke("?", pts)
    with pytest.raises(FormatError, match=r"^free_order: expected true or false, got the string 'yes'"):
        Sketch(720, 720, (Stroke("trunk", pts),), free_order="yes")


def test_free_order_file_errors(tmp_path):
    doc = base_doc(3)
    doc["order"] = "free"
    doc["strokes"][2]["part"] = "trunk"
    assert load_error(tmp_path, doc).startswith("strokes[2].part: part 'trunk' is drawn twice (first as strokes[0])")
    doc["strokes"][2]["part"] = None
    assert load_sketch(write_doc(tmp_path, doc)).parts == ("trunk", "shoulder_l", None)


# --------------------------------------------------------------------------- editing


def test_build_up_and_undo():
    sk = Sketch(720, 720, (Stroke("trunk", stroke_points(0)),), "walk")
    for k in range(1, 7):
        assert sk.next_part == PART_NAMES[k]
        sk = sk.with_stroke(Stroke(sk.next_part, stroke_points(k)))
    assert sk == base_sketch() and sk.next_part is None
    assert sk.without_last() == base_sketch(6)
    with pytest.raises(FormatError, match=r"^strokes: a sketch holds 1 to 7 strokes \(one per part\), got 8"):
        sk.with_stroke(Stroke("trunk", stroke_points(0)))
    with pytest.raises(FormatError, match=r"^strokes\[2\]\.part: expected 'shoulder_r'"):
        base_sketch(2).with_stroke(Stroke("arm_l", stroke_points(3)))
    with pytest.raises(ValueError, match="cannot undo the only stroke"):
        base_sketch(1).without_last()


def test_translated_and_scaled_golden():
    sk = Sketch(200, 100, (Stroke("trunk", [[100.0, 50.0], [110.0, 40.0]]),))
    assert sk.translated(5, -2.5).strokes[0].points.tolist() == [[105.0, 47.5], [115.0, 37.5]]
    # about the canvas centre (100, 50) by default
    assert sk.scaled(2.0).strokes[0].points.tolist() == [[100.0, 50.0], [120.0, 30.0]]
    assert sk.scaled(0.5, origin=(0.0, 0.0)).strokes[0].points.tolist() == [[50.0, 25.0], [55.0, 20.0]]
    for bad in (0.0, -1.0, math.nan, math.inf):
        with pytest.raises(ValueError, match="scale factor"):
            sk.scaled(bad)
    with pytest.raises(ValueError, match="translation must be finite"):
        sk.translated(math.nan, 0)
    with pytest.raises(FormatError, match="lies more than a canvas size outside"):
        sk.translated(1000, 0)


def test_polylines_are_writable_tensor_copies():
    sk = base_sketch(2)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        pls = sk.polylines(dtype=torch.float32)
    assert [p.shape for p in pls] == [(8, 2), (8, 2)] and pls[0].dtype == torch.float32
    pls[0][0, 0] = -1.0
    assert sk.strokes[0].points[0, 0] == 100.0


# --------------------------------------------------------------------------- mirroring


def test_mirror_complete_sketch():
    sk = base_sketch(width=720, height=500)
    m = sk.mirrored()
    assert m.parts == PART_NAMES and not m.free_order
    for k in range(7):
        expected = sk.strokes[PART_MIRROR[k]].points.copy()
        expected[:, 0] = 720.0 - expected[:, 0]
        np.testing.assert_array_equal(m.strokes[k].points, expected)
    # shoulder_l of the mirror is the old shoulder_r, drawn in the same direction
    assert m.strokes[1].points[0].tolist() == [720.0 - 200.0, 100.0]
    assert m.mirrored() == sk  # exact: the test points lie on a 1/4 px grid


@pytest.mark.parametrize("n", [1, 3, 5, 7])
def test_mirror_paired_prefix_stays_fixed(n):
    m = base_sketch(n).mirrored()
    assert m.parts == PART_NAMES[:n] and not m.free_order


@pytest.mark.parametrize("n", [2, 4, 6])
def test_mirror_unpaired_side(n):
    sk = base_sketch(n)
    with pytest.raises(ValueError, match=f"lacks {PART_NAMES[n - 1]}.*allow_free_order=True"):
        sk.mirrored()
    m = sk.mirrored(allow_free_order=True)
    # drawing order kept, each part renamed: trunk, shoulder_l -> trunk, shoulder_r
    assert m.free_order and m.parts == tuple(PART_NAMES[PART_MIRROR[k]] for k in range(n))
    assert m.parts[-1] == PART_NAMES[n]
    back = m.mirrored()
    assert back.parts == sk.parts and back.free_order


def test_mirror_free_order_keeps_order_and_unknowns():
    pts = [[10.0, 20.0], [30.5, 40.0]]
    sk = Sketch(100, 100, (Stroke("arm_r", pts), Stroke(None, pts), Stroke("trunk", pts)), free_order=True)
    m = sk.mirrored()
    assert m.parts == ("arm_l", None, "trunk") and m.free_order
    assert m.strokes[1].points.tolist() == [[90.0, 20.0], [69.5, 40.0]]


def test_dumps_layout():
    text = dumps_sketch(base_sketch(2))
    lines = text.splitlines()
    assert lines[0] == "{" and lines[1] == '  "canvas": {"width": 720, "height": 720},'
    assert lines[3].startswith('    {"part": "trunk", "points": [[100.0, 100.0], [102.25, 110.5]')
    assert lines[-2] == '  "category": "walk"' and text.endswith("}\n")
    assert json.loads(text) == base_sketch(2).to_dict()
