"""Mocap readers by extension (one table): a format registered outside the package
(``tests/plugins/toy_format.py``) loads alone, is found by folder scans beside a real BVH,
and is built into a database from the command line (``--plugin``) and from a build config
(``plugins:``); load and scan agree for every registered extension."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from sketchfit.cli import main
from sketchfit.database.build import source_files
from sketchfit.database.config import DatabaseConfig, SourceConfig
from sketchfit.database.store import load_database
from sketchfit.errors import MotionFormatError
from sketchfit.mocap import READERS, load_motion, motion_files, register_reader
from sketchfit.mocap.deepmimic import default_clip_paths
from sketchfit.mocap.load import known_extensions, reader_for
from sketchfit.plugins import load_plugins
from tests.mocap.test_io_errors import SMALL_AMC, SMALL_ASF, SMALL_BVH

ROOT = Path(__file__).resolve().parents[2]
TOY = str(Path(__file__).resolve().parents[1] / "plugins" / "toy_format.py")
#: a small build: every frame kept, no mirror images, two views
DB_YAML = "sources:\n  - {path: %s}\nselection: {threshold_m2: 0.0}\nmirror: false\nviews: {yaws: 2, pitches: [0.0]}\n"


def toy_text(frames: int = 12) -> str:
    """A ``.toyposes`` clip: the left arm rises, the right elbow and the left knee bend, the
    right thigh swings forward, the pelvis drifts: every frame a different pose."""
    lines = ["toyposes 30"]
    for t in range(frames):
        a = t / (frames - 1)
        lines.append(json.dumps({"root_m": [0.1 * a, 0.9, 0.05 * a], "rotvecs": {
            "shoulder_l": [0.0, 0.0, -1.4 * a], "elbow_r": [-1.2 * a, 0.0, 0.0], "knee_l": [1.0 * a, 0.0, 0.0],
            "hip_r": [-0.6 * a, 0.0, 0.0]}}))
    return "\n".join(lines) + "\n"


@pytest.fixture
def toy(tmp_path) -> Path:
    """A folder ``clips/`` holding a toy clip and a text file that is no clip; the plugin imported."""
    load_plugins([TOY])
    folder = tmp_path / "clips"
    folder.mkdir()
    (folder / "notes.txt").write_text("not a clip\n")
    (folder / "swing.toyposes").write_text(toy_text())
    return folder / "swing.toyposes"


@pytest.fixture
def unimported(monkeypatch):
    """As in an interpreter that never imported the toy plugin (restored after the test)."""
    load_plugins([TOY])
    monkeypatch.delitem(READERS, "toyposes")
    for name, module in list(sys.modules.items()):
        if getattr(module, "__file__", None) == TOY:
            monkeypatch.delitem(sys.modules, name)


def test_a_format_registered_outside_the_package_loads(toy, tmp_path):
    m = load_motion(toy)
    assert m.source_format == "toyposes" and m.name == "swing" and m.num_frames == 12 and m.fps == 30.0
    # the file's numbers: frame 11's left shoulder is turned -1.4 rad about z; its pelvis at (0.1, 0.9, 0.05)
    turn = m.local_rotations[11, 4]
    assert np.allclose(turn, [[np.cos(1.4), np.sin(1.4), 0], [-np.sin(1.4), np.cos(1.4), 0], [0, 0, 1]])
    assert np.allclose(m.root_translation_m[11], [0.1, 0.9, 0.05]) and np.allclose(m.local_rotations[0], np.eye(3))
    bad = tmp_path / "bad.toyposes"
    bad.write_text("toyposes 30\n{\"root_m\": [0, 1]}\n")
    with pytest.raises(MotionFormatError, match=r"bad.toyposes:2: not a pose"):
        load_motion(bad)
    with pytest.raises(MotionFormatError, match=r"unknown motion format.*expected .*\.bvh.*\.toyposes"):
        load_motion(tmp_path / "clips" / "notes.txt")  # the error lists every registered format


def test_a_folder_scan_finds_the_toy_clip_beside_a_real_bvh(toy, shared_data):
    bvh = toy.parent / "sub" / "131_01.bvh"
    bvh.parent.mkdir()
    bvh.symlink_to(shared_data / "cmu_bvh" / "131_01.bvh")
    (toy.parent / "sub" / "skeleton.asf").write_text(SMALL_ASF)  # a companion, not a clip
    assert motion_files(toy.parent) == [bvh, toy]
    assert [f for _, f in source_files(DatabaseConfig(sources=(SourceConfig(path=str(toy.parent)),)))] == [bvh, toy]
    assert load_motion(bvh).source_format == "bvh" and load_motion(toy).num_frames == 12


def test_without_the_plugin_the_toy_clip_is_not_a_motion_file(toy, unimported, capsys):
    assert motion_files(toy.parent) == [] and reader_for(toy) is None
    with pytest.raises(MotionFormatError, match="unknown motion format"):
        load_motion(toy)
    cfg = toy.parent.parent / "db.yaml"
    cfg.write_text(DB_YAML % toy.parent)
    assert main(["build-db", "--config", str(cfg), "--out", str(toy.parent.parent / "x.npz"), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "holds no motion file" in err and ".bvh" in err and ".toyposes" not in err


def assert_toy_database(path: Path, toy: Path) -> None:
    """The database holds the toy clip's 12 frames, each pose the clip's own joints."""
    db = load_database(path)
    assert db.clip_names == ("swing",) and db.num_poses == 12 and db.num_entries == 24
    assert db.pose_frame.tolist() == list(range(12)) and not db.pose_mirrored.any()
    world = load_motion(toy).joint_positions()
    assert np.allclose(db.joints.numpy(), world - world[:, :1], atol=1e-5)  # pelvis at 0, facing +z already


def test_the_cli_builds_a_database_from_a_folder_with_a_toy_clip(toy, unimported, tmp_path):
    cfg = tmp_path / "db.yaml"
    cfg.write_text(DB_YAML % toy.parent)
    out = tmp_path / "toy.npz"
    assert main(["build-db", "--config", str(cfg), "--out", str(out), "--quiet", "--plugin", TOY]) == 0
    assert_toy_database(out, toy)
    assert load_database(out).config.plugins == (TOY,)  # the build's dependency is recorded
    # inspect and synth-sketches (a folder: its motion files) read it too
    assert main(["inspect", str(toy), "--plugin", TOY]) == 0
    assert main(["synth-sketches", str(toy.parent), "--out", str(tmp_path / "s"), "--count", "2", "--plugin", TOY]) == 0
    truths = [json.loads(p.read_text()) for p in sorted((tmp_path / "s" / "truth").glob("*.json"))]
    assert len(truths) == 2 and {t["clip"] for t in truths} == {"swing"} and all(0 <= t["frame"] < 12 for t in truths)


def test_a_build_config_names_the_plugin(toy, unimported, tmp_path):
    cfg = tmp_path / "cfg" / "db.yaml"
    cfg.parent.mkdir()
    cfg.write_text(DB_YAML % toy.parent + f"plugins: [{os.path.relpath(TOY, cfg.parent)}]\n")  # relative to the config
    out = tmp_path / "toy.npz"
    assert main(["build-db", "--config", str(cfg), "--out", str(out), "--quiet"]) == 0
    assert_toy_database(out, toy)
    # and from a fresh interpreter, where only the config names the plugin
    fresh = tmp_path / "fresh.npz"
    run = subprocess.run([sys.executable, "-m", "sketchfit.cli", "build-db", "--config", str(cfg), "--out", str(fresh),
                          "--quiet"], capture_output=True, text=True, timeout=300,
                         env=dict(os.environ, PYTHONPATH=str(ROOT), OMP_NUM_THREADS="1"))
    assert run.returncode == 0, run.stderr
    assert fresh.read_bytes() == out.read_bytes()


def samples(folder: Path) -> dict[str, list[Path]]:
    """Per registered extension, a motion file and files of that extension that are none."""
    folder.mkdir()
    clip = default_clip_paths()[0].read_text()
    text = {".bvh": SMALL_BVH, ".amc": SMALL_AMC, ".txt": clip, ".json": clip, ".toyposes": toy_text(3)}
    out = {}
    for ext in known_extensions():
        assert ext in text, f"no sample of registered extension {ext}: add one to this test"
        good = folder / f"clip{ext}"
        good.write_text(text[ext])
        decoy = folder / f"decoy{ext}"
        decoy.write_text('{"frames": []}\n' if ext in (".txt", ".json") else "not a clip\n")
        out[ext] = [good, decoy]
    (folder / "clip.asf").write_text(SMALL_ASF)  # the .amc's skeleton
    return out


def test_load_and_scan_agree_for_every_registered_extension(tmp_path):
    """A file a scan finds is handed to its reader (it loads, or its reader says what is wrong
    with it); a file a scan skips is refused as no motion file."""
    load_plugins([TOY])
    files = samples(tmp_path / "all")
    found = motion_files(tmp_path / "all")
    for path in sorted((tmp_path / "all").iterdir()):
        try:
            load_motion(path)
            loaded, reason = True, ""
        except MotionFormatError as e:
            loaded, reason = False, e.reason
        refused = reason.startswith("unknown motion format") or "holds no motion" in reason
        assert (path in found) == (not refused), (path.name, reason)
        assert loaded == (path in [good for good, _ in files.values()]), (path.name, reason)
    # the sniffed extensions: their decoys (and the .asf) are not found; the others' decoys are, and fail to load
    assert sorted(f.name for f in found) == sorted(
        [g.name for g, _ in files.values()] + [f"decoy{e}" for e in (".bvh", ".amc", ".toyposes")])
    # the DeepMimic clip as .json: loaded alone before, skipped by database folders (now one table)
    assert [f.name for _, f in source_files(DatabaseConfig(sources=(SourceConfig(path=str(tmp_path / "all")),)))
            if f.suffix == ".json"] == ["clip.json"]


def test_a_lone_asf_is_refused_and_reader_names_and_extensions_are_checked(tmp_path):
    asf = tmp_path / "tiny.asf"
    asf.write_text(SMALL_ASF)
    with pytest.raises(MotionFormatError, match="give its .amc motion file"):
        load_motion(asf)

    def read(path, **_):
        raise AssertionError

    with pytest.raises(ValueError, match="taken"):
        register_reader("bvh", [".bvh2"], read)
    with pytest.raises(ValueError, match="read by 'bvh' already"):
        register_reader("other", [".BVH"], read)  # a second reader of .bvh needs a sniff
    with pytest.raises(ValueError, match="read by 'asf/amc' already"):
        register_reader("other", [".asf"], read)  # the .amc's companion is no motion file
    with pytest.raises(ValueError, match="suffixes like"):
        register_reader("other", ["bvh"], read)
    assert "other" not in READERS and reader_for(tmp_path / "x.bvh").name == "bvh"


def test_a_sniffing_reader_shares_an_extension_and_is_asked_first(tmp_path, monkeypatch):
    monkeypatch.setattr("sketchfit.mocap.load.READERS", dict(READERS))  # this reader stays in this test
    from sketchfit.mocap import load

    seen = []
    marked, plain = tmp_path / "m.bvh", tmp_path / "p.bvh"

    def read(path, **options):
        seen.append(options)
        return load.load_motion(plain)

    load.register_reader("marked-bvh", [".bvh"], read, lambda p: p.read_text().startswith("MARKED"))
    marked.write_text("MARKED\n")
    plain.write_text(SMALL_BVH)
    assert load.reader_for(marked).name == "marked-bvh" and load.reader_for(plain).name == "bvh"
    assert load.load_motion(marked, fps=50.0).num_frames == 3  # read by the sniffing reader: it read p.bvh
    assert seen == [{"asf": None, "unit_m": None, "fps": 50.0}]
    assert load.motion_files(tmp_path) == [marked, plain]


@pytest.mark.slow
def test_a_dask_build_imports_the_configs_plugin_in_every_worker(toy, tmp_path):
    """Worker processes get the config, not the client's readers: each imports the plugin."""
    pytest.importorskip("distributed", reason="the dask extra (pip install -e '.[dask]') runs this")
    cfg = tmp_path / "db.yaml"
    cfg.write_text(DB_YAML % toy.parent + f"plugins: [{TOY}]\n")
    serial, dask = tmp_path / "serial.npz", tmp_path / "dask.npz"
    assert main(["build-db", "--config", str(cfg), "--out", str(serial), "--quiet"]) == 0
    assert main(["build-db", "--config", str(cfg), "--out", str(dask), "--quiet", "--scheduler", "local:2"]) == 0
    assert_toy_database(dask, toy)
    assert serial.read_bytes() == dask.read_bytes()
