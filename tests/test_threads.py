"""One torch thread for the command line and the app unless the environment says otherwise
(issue 23, defect 18: a serial fit took 11.6 s with torch's default threads and 2.5 s with one
on a busy machine; the measurements are in :mod:`sketchfit.threads`)."""

from __future__ import annotations

import torch

from sketchfit.threads import use_measured_threads


def test_one_thread_unless_the_environment_chose(monkeypatch):
    before = torch.get_num_threads()
    try:
        monkeypatch.delenv("OMP_NUM_THREADS", raising=False)
        monkeypatch.delenv("SKETCHFIT_THREADS", raising=False)
        torch.set_num_threads(2)
        assert use_measured_threads() == 1 and torch.get_num_threads() == 1
        monkeypatch.setenv("SKETCHFIT_THREADS", "2")
        assert use_measured_threads() == 2
        monkeypatch.setenv("SKETCHFIT_THREADS", "zero")  # not a count: left as it is
        assert use_measured_threads() == 2
        monkeypatch.delenv("SKETCHFIT_THREADS")
        monkeypatch.setenv("OMP_NUM_THREADS", "2")  # the user's own choice stays
        torch.set_num_threads(2)
        assert use_measured_threads() == 2
    finally:
        torch.set_num_threads(before)


def test_the_command_line_fits_on_one_thread(monkeypatch, tmp_path):
    from sketchfit.cli import main

    before = torch.get_num_threads()
    try:
        monkeypatch.delenv("OMP_NUM_THREADS", raising=False)
        monkeypatch.delenv("SKETCHFIT_THREADS", raising=False)
        torch.set_num_threads(2)
        main(["fit", str(tmp_path / "none-*.json"), "--out", str(tmp_path / "out"), "--quiet"])  # no files: exit 2
        assert torch.get_num_threads() == 1
    finally:
        torch.set_num_threads(before)
