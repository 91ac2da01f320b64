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


def test_a_database_that_does_not_load_is_one_line_and_exit_2(tmp_path, capsys, monkeypatch):
    _never_serve(monkeypatch)
    bad = tmp_path / "db.npz"
    bad.write_bytes(b"not a zip")
    with pytest.raises(SystemExit) as e:
        main(["--database", str(bad)])
    err = capsys.readouterr().err
    assert e.value.code == 2 and "db.npz" in err and len(err.strip().splitlines()) == 1, err
