"""``enabled: auto`` for the LSH index and the first stage (issue 26, item 4): decided by the
database's size at build time, and the file stores what was decided."""

from __future__ import annotations

import dataclasses

import pytest

from sketchfit.database.build import build_database
from sketchfit.database.config import (
    AUTO_FIRST_STAGE_ENTRIES,
    AUTO_LSH_ENTRIES,
    DatabaseConfig,
    FirstStageConfig,
    GraphConfig,
    LSHConfig,
    load_database_config,
)
from sketchfit.errors import ConfigError
from tests.conftest import SMALL

AUTO = DatabaseConfig(lsh=LSHConfig(enabled="auto"), first_stage=FirstStageConfig(enabled="auto"))


@pytest.mark.parametrize("entries, lsh, first", [
    (AUTO_LSH_ENTRIES - 1, False, False), (AUTO_LSH_ENTRIES, True, False),
    (AUTO_FIRST_STAGE_ENTRIES - 1, True, False), (AUTO_FIRST_STAGE_ENTRIES, True, True)])
def test_auto_follows_the_size(entries, lsh, first):
    r = AUTO.resolved(entries)
    assert (r.lsh.enabled, r.first_stage.enabled) == (lsh, first)
    assert r.lsh.k == AUTO.lsh.k and r.first_stage.dims == AUTO.first_stage.dims  # the rest kept


def test_auto_keeps_what_is_set_and_a_graph_needs_its_indexes():
    fixed = DatabaseConfig(lsh=LSHConfig(enabled=True), first_stage=FirstStageConfig(enabled=False))
    assert fixed.resolved(10).lsh.enabled is True and fixed.resolved(10 ** 7).first_stage.enabled is False
    graph = dataclasses.replace(AUTO, graph=GraphConfig(enabled=True))
    assert graph.resolved(AUTO_FIRST_STAGE_ENTRIES).graph.enabled is True
    with pytest.raises(ValueError, match="'auto' built no first stage for 60000 entries"):
        graph.resolved(60_000)


def test_a_config_file_says_auto_and_nothing_else(tmp_path):
    good = tmp_path / "good.yaml"
    good.write_text("lsh: {enabled: auto}\nfirst_stage: {enabled: auto, dims: 64}\n")
    cfg = load_database_config(good)
    assert cfg.lsh.enabled == "auto" and cfg.first_stage.enabled == "auto" and cfg.first_stage.dims == 64
    bad = tmp_path / "bad.yaml"
    bad.write_text("first_stage: {enabled: sometimes}\n")
    with pytest.raises(ConfigError, match="first_stage.enabled must be true, false or auto, got 'sometimes'"):
        load_database_config(bad)


@pytest.mark.slow
def test_a_small_build_with_auto_stores_what_it_decided(monkeypatch):
    """A build of SMALL (hundreds of entries) with the thresholds moved below its size gets both
    indexes; with the real thresholds neither; the stored config holds booleans."""
    from sketchfit.database import config as config_module

    cfg = dataclasses.replace(SMALL, lsh=LSHConfig(enabled="auto"), first_stage=FirstStageConfig(enabled="auto", dims=8))
    plain = build_database(cfg)
    assert plain.lsh is None and plain.first_stage is None
    assert plain.config.lsh.enabled is False and plain.config.first_stage.enabled is False
    monkeypatch.setattr(config_module, "AUTO_LSH_ENTRIES", 10)
    monkeypatch.setattr(config_module, "AUTO_FIRST_STAGE_ENTRIES", 10)
    both = build_database(cfg)
    assert both.lsh is not None and both.first_stage is not None
    assert both.config.lsh.enabled is True and both.config.first_stage.enabled is True
