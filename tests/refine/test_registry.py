"""Stages by name (issue 24, item 2): a stage registered from outside the package runs through
``FitSettings``, ``sketchfit fit --method`` and a fitting config, in worker processes too."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from sketchfit.cli import main
from sketchfit.fitting.fitter import FitSettings
from sketchfit.fitting.synth import synthesize
from sketchfit.mocap.deepmimic import default_clip_paths
from sketchfit.refine import PSO, STAGES, RefineConfig, register_stage
from sketchfit.refine.registry import load_plugins, method_name, method_stages

ROOT = Path(__file__).resolve().parents[2]
TOY = str(Path(__file__).resolve().parents[1] / "plugins" / "toy_stage.py")


@pytest.fixture(scope="module")
def sketch(tmp_path_factory):
    out = tmp_path_factory.mktemp("sketches")
    synthesize(default_clip_paths()[:1], out, count=2, seed=3)
    return sorted(out.glob("*.json"))


def result(out: Path, sketch: Path) -> dict:
    return json.loads((out / f"{sketch.stem}.result.json").read_text())


@pytest.mark.slow
def test_a_stage_registered_outside_the_package_runs_through_the_cli_and_a_config(db_file, sketch, tmp_path):
    common = ["--database", db_file, "--particles", "6", "--iterations", "4", "--quiet"]
    assert main(["fit", str(sketch[0]), "--out", str(tmp_path / "pso"), "--method", "pso", *common]) == 0
    assert main(["fit", str(sketch[0]), "--out", str(tmp_path / "toy"), "--plugin", TOY, "--method", "pso+hillclimb",
                 *common]) == 0
    pso, toy = result(tmp_path / "pso", sketch[0]), result(tmp_path / "toy", sketch[0])
    assert toy["method"] == "pso+hillclimb" and pso["method"] == "pso"
    # the toy stage ran with its defaults: its start plus 5 rounds of 8 moves scored
    assert toy["evaluations"] == pso["evaluations"] + 1 + 5 * 8
    # it starts from the swarm's pose and only climbs: the best fitness (score less the 2D term) never drops
    assert toy["history"][-1] >= pso["history"][-1] and len(toy["history"]) == len(pso["history"]) + 6
    assert toy["settings"]["plugins"] == [TOY]
    # a config spells the method as a list, names the plugin file relative to itself, sets the stage's
    # settings, and fits in two worker processes (each imports the plugin)
    cfg = tmp_path / "cfg" / "fit.yaml"
    cfg.parent.mkdir()
    cfg.write_text(f"sketches: [{sketch[0]}, {sketch[1]}]\ndatabase: {db_file}\nout: out\njobs: 2\n"
                   f"plugins: [{os.path.relpath(TOY, cfg.parent)}]\nmethod: [pso, hillclimb]\n"
                   "refine:\n  pso: {particles: 6, iterations: 4}\n  stage_settings: {hillclimb: {steps: 2, batch: 3}}\n")
    assert main(["fit", "--config", str(cfg), "--quiet"]) == 0
    listed = result(cfg.parent / "out", sketch[0])
    assert listed["method"] == "pso+hillclimb" and listed["evaluations"] == pso["evaluations"] + 1 + 2 * 3
    assert result(cfg.parent / "out", sketch[1])["method"] == "pso+hillclimb"
    # and from a fresh interpreter, where only the config names the plugin
    fresh = subprocess.run([sys.executable, "-m", "sketchfit.cli", "fit", "--config", str(cfg), "--out",
                            str(tmp_path / "fresh"), "--jobs", "1", "--quiet"], capture_output=True, text=True,
                           timeout=300, env=dict(os.environ, PYTHONPATH=str(ROOT)))
    assert fresh.returncode == 0, fresh.stderr
    assert result(tmp_path / "fresh", sketch[0])["evaluations"] == listed["evaluations"]


def test_unknown_methods_stage_settings_and_plugins_are_one_line_errors(db_file, sketch, tmp_path, capsys):
    args = ["fit", str(sketch[0]), "--database", db_file, "--out", str(tmp_path / "o"), "--quiet"]
    assert main([*args, "--method", "bogus"]) == 2
    err = capsys.readouterr().err
    assert "bogus" in err and "pso+grad" in err and err.count("\n") == 1
    assert main([*args, "--plugin", str(tmp_path / "missing.py")]) == 2
    err = capsys.readouterr().err
    assert "missing.py" in err and "could not be imported" in err and err.count("\n") == 1
    cfg = tmp_path / "bad.yaml"
    cfg.write_text(f"sketches: [{sketch[0]}]\nrefine:\n  stage_settings: {{nosuch: {{steps: 1}}}}\n")
    assert main(["fit", "--config", str(cfg)]) == 2
    err = capsys.readouterr().err
    assert str(cfg) in err and "nosuch" in err and err.count("\n") == 1
    load_plugins([TOY])
    cfg.write_text(f"sketches: [{sketch[0]}]\nplugins: [{TOY}]\nrefine:\n  stage_settings: {{hillclimb: {{steps: 0}}}}\n")
    assert main(["fit", "--config", str(cfg)]) == 2  # the stage's own check, at load time
    err = capsys.readouterr().err
    assert "hillclimb" in err and err.count("\n") == 1
    assert not (tmp_path / "o").exists()


def test_methods_are_names_stage_lists_or_stages_joined_by_plus():
    assert method_stages("pso+grad") == ("pso", "grad") and method_stages("none") == ()
    assert method_stages(["pso", "polish"]) == ("pso", "grad")  # polish is the gradient stage's other name
    assert FitSettings(method=["pso", "grad"]).method == "pso+grad"
    assert FitSettings(method="grad+pso").method == "grad+pso"  # any order of registered stages
    assert method_name([]) == "none"
    stages = RefineConfig(pso=PSO(particles=3)).stages("grad+pso")
    assert [s.name for s in stages] == ["grad", "pso"] and stages[1].particles == 3
    with pytest.raises(ValueError, match="method must be one of"):
        FitSettings(method="pso+nosuch")


def test_a_stage_name_cannot_be_taken_twice():
    from dataclasses import dataclass

    @dataclass(frozen=True)
    class Other:
        name = "pso"

        def __call__(self, *a):
            raise AssertionError

    with pytest.raises(ValueError, match="taken"):
        register_stage(Other)
    with pytest.raises(ValueError, match="taken"):
        register_stage(Other, "polish")
    with pytest.raises(ValueError, match="name"):
        register_stage(Other, "a+b")
    assert STAGES["pso"] is PSO
    register_stage(PSO)  # the same class again is no error
