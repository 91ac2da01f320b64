"""The app's start refuses bad presets and databases with one line and exit 2 (issue 23,
defect 12): every preset that would fail at the first stroke or fit fails at start."""

from __future__ import annotations

import pytest

from sketchfit.ui.app import main

def _never_serve(monkeypatch) -> None:
    """Presets that pass would load the default database and serve: fail instead of hanging."""
    import sketchfit.database.store as store
    import sketchfit.ui.app as app

    def refuse(*a, **k):
        raise AssertionError("the presets were accepted")

    monkeypatch.setattr(store, "default_database", refuse)
    monkeypatch.setattr(app, "launch", refuse)


GOOD = "canvas_px: 720\nmethods: [grad, pso+grad]\nmethod: grad\n"


@pytest.mark.parametrize("text, says", [
    ("canvas_px: [720\n", "presets.yaml"),  # not YAML
    (GOOD + "colour: red\n", "colour"),
    ("canvas_px: 0\n", "canvas_px"),
    ("canvas_px: 100000\n", "canvas_px"),
    ("budget_s: -1\n", "budget"),
    ("methods: [grad, magic]\nmethod: grad\n", "methods"),
    (GOOD + "top_k: 0\n", "top_k"),
    (GOOD + "top_k: 100000\n", "top_k"),
    (GOOD + "alternatives: -3\n", "alternatives"),
    (GOOD + "refine: {pso: {particles: 0}}\n", "particles"),
    (GOOD + "refine: {polish: {steps: 0}}\n", "steps"),
    (GOOD + "seed: -1\n", "seed"),
])
def test_bad_presets_are_one_line_and_exit_2(tmp_path, capsys, monkeypatch, text, says):
    _never_serve(monkeypatch)
    f = tmp_path / "presets.yaml"
    f.write_text(text)
    with pytest.raises(SystemExit) as e:
        main(["--presets", str(f)])
    err = capsys.readouterr().err
    assert e.value.code == 2 and says in err and len(err.strip().splitlines()) == 1, err


def test_a_plugin_that_does_not_import_and_a_method_it_would_register_are_one_line_and_exit_2(
        tmp_path, capsys, monkeypatch):
    _never_serve(monkeypatch)
    with pytest.raises(SystemExit) as e:
        main(["--plugin", str(tmp_path / "missing.py")])
    err = capsys.readouterr().err
    assert e.value.code == 2 and "missing.py" in err and len(err.strip().splitlines()) == 1, err
    f = tmp_path / "presets.yaml"
    f.write_text("methods: [grad, pso+nosuchstage]\nmethod: grad\n")
    with pytest.raises(SystemExit) as e:
        main(["--presets", str(f)])
    err = capsys.readouterr().err
    assert e.value.code == 2 and "nosuchstage" in err and len(err.strip().splitlines()) == 1, err


def test_a_database_that_does_not_load_is_one_line_and_exit_2(tmp_path, capsys, monkeypatch):
    _never_serve(monkeypatch)
    bad = tmp_path / "db.npz"
    bad.write_bytes(b"not a zip")
    with pytest.raises(SystemExit) as e:
        main(["--database", str(bad)])
    err = capsys.readouterr().err
    assert e.value.code == 2 and "db.npz" in err and len(err.strip().splitlines()) == 1, err


@pytest.mark.slow
def test_ctrl_c_leaves_no_temporary_files(small_db, tmp_path):
    """Before: ``sketchfit-view-*``, ``sketchfit-*`` (the user's sketch and result) and the
    fitting processes' ``pymp-*`` stayed in ``$TMPDIR`` after a clean Ctrl-C."""
    import json
    import os
    import signal
    import socket
    import subprocess
    import sys
    import time
    from pathlib import Path

    import numpy as np
    from conftest import figure
    from gradio_client import Client

    from sketchfit.database import save_database

    root = Path(__file__).resolve().parents[2]
    db = save_database(small_db, tmp_path / "db.npz")
    tmp = tmp_path / "T"
    tmp.mkdir()
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    env = dict(os.environ, TMPDIR=str(tmp), GRADIO_TEMP_DIR=str(tmp / "gradio"), OMP_NUM_THREADS="1",
               PYTHONPATH=str(root) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    app = subprocess.Popen([sys.executable, str(root / "app.py"), "--database", str(db), "--port", str(port)],
                           env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        client = None
        for _ in range(240):
            try:
                client = Client(f"http://127.0.0.1:{port}/", verbose=False)
                break
            except Exception:  # not up yet
                time.sleep(0.5)
        assert client is not None, "the app did not start"
        strokes = json.dumps({"strokes": [np.asarray(p).tolist() for p in figure(small_db, 60)]})
        client.predict("any", False, strokes, api_name="/on_strokes")
        status = client.predict("grad", 0.3, api_name="/on_fit")[0]
        assert "score" in status, status
        made = {p.name for p in tmp.iterdir()}
        assert any(n.startswith("sketchfit-app-") for n in made), made  # the app wrote its files there
        app.send_signal(signal.SIGINT)
        assert app.wait(60) == 0
    finally:
        if app.poll() is None:
            app.kill()
    left = sorted(p.name for p in tmp.iterdir() if p.name != "gradio")
    assert left == [], left
    kept = [p.name for p in (tmp / "gradio").rglob("*") if p.is_file()]
    assert not any(n in ("sketch.json", "pose.result.json", "pose.bvh", "pose.glb") for n in kept), kept


def test_the_server_caps_the_c_allocators_arenas():
    """Its memory levels off under many pages only with the cap (report/soak.md): the call
    must take effect where the C library is glibc."""
    import platform

    from sketchfit.ui.app import MALLOC_ARENAS, bound_malloc_arenas

    if platform.libc_ver()[0] != "glibc":
        pytest.skip("mallopt(M_ARENA_MAX) is glibc's")
    assert MALLOC_ARENAS >= 1 and bound_malloc_arenas() is True
