"""A descriptor variant written outside the package (tests/plugins/toy_descriptor.py) flows
through the database build, the retrieval kernel and the refinement objective alike: a
database built with it retrieves its own entries first, its file keeps the variant's name,
and the objective describes strokes and poses with it."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch
from conftest import draw_entry

from sketchfit.database.build import build_database
from sketchfit.database.config import DatabaseConfig, LSHConfig, SourceConfig, ViewConfig
from sketchfit.database.selection import SelectionConfig
from sketchfit.database.store import load_database, save_database
from sketchfit.database.table import DatabaseError
from sketchfit.descriptor import DESCRIPTORS, Descriptor
from sketchfit.fitting.fitter import objective_for
from sketchfit.mocap.deepmimic import default_clip_paths
from sketchfit.plugins import load_plugins
from sketchfit.refine import Fitness
from sketchfit.retrieval import RetrievalSession

TOY = str(Path(__file__).resolve().parents[1] / "plugins" / "toy_descriptor.py")


def tiny_config() -> DatabaseConfig:
    """Two default clips, a coarse selection, 4 yaws: a few hundred entries, built in seconds."""
    clips = [p for p in default_clip_paths() if any(n in p.name for n in ("walk", "punch"))]
    return DatabaseConfig(sources=tuple(SourceConfig(path=str(p)) for p in clips),
                          selection=SelectionConfig(threshold_m2=0.01), views=ViewConfig(yaws=4, pitches=(0.0,)),
                          lsh=LSHConfig(enabled=False), plugins=(TOY,))


@pytest.fixture(scope="module")
def dbs():
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    cfg = tiny_config()
    yield build_database(cfg), build_database(cfg, descriptor="toy-log-arp")
    torch.set_num_threads(n)


def test_the_build_describes_with_the_variant_and_records_its_name(dbs):
    plain, toy = dbs
    assert type(toy.descriptor).__name__ == "LogARP" and toy.descriptor.arp == toy.arp
    assert toy.info["descriptor"] == "toy-log-arp" and "descriptor" not in plain.info
    assert type(plain.descriptor) is Descriptor
    assert torch.equal(toy.entry_pose, plain.entry_pose)  # the same entries, in the same order
    assert not torch.equal(toy.descriptors, plain.descriptors)
    e = toy.num_entries // 3
    joints = toy.joints[int(toy.entry_pose[e])][None]
    from sketchfit.render.views import ViewSet

    view = ViewSet((float(toy.entry_yaw[e]),), (float(toy.entry_pitch[e]),))
    row = toy.descriptor.describe_poses(joints, view, toy.frame)[0, 0].half()
    assert torch.equal(toy.descriptors[e], row)


@pytest.mark.parametrize("share", [0.2, 0.5, 0.8])
def test_a_variant_database_retrieves_its_own_entries_first(dbs, share):
    _, toy = dbs
    e = int(toy.num_entries * share)
    session = RetrievalSession(toy, index="exact")
    strokes = draw_entry(toy, e)
    for s in strokes:
        session.add_stroke(s)
    top = session.top(3)
    assert int(toy.entry_pose[top[0].entry]) == int(toy.entry_pose[e]) and top[0].score > 0.99
    # the session's queries are the variant's descriptors of the strokes (in their chain's order)
    q = session.queries[0].desc
    for d, same in ((toy.descriptor, True), (Descriptor(toy.arp), False)):
        ways = [d.describe_polylines([p.float()], session.centre, session.grid.radii, 720.0).float()
                for p in (strokes[0], strokes[0].flip(0))]
        assert any(torch.equal(q, w) for w in ways) is same

    # the objective describes with the variant too: its queries, and the entry's pose scores ~1
    obj = objective_for(toy, dict(enumerate(strokes)), top[0])
    assert type(obj.descriptor).__name__ == "LogARP"
    want = obj.descriptor.describe_polylines([obj.strokes[0]], obj.frame.centre_px, obj.frame.radius_px,
                                             obj.frame.size_px)
    assert torch.equal(obj.queries[0], want)
    from sketchfit.database.poses import entry_poses

    pose = entry_poses(toy, [top[0].entry])
    assert float(obj(pose)[0]) > 0.97 and float(Fitness(obj)(pose)[0]) == float(obj(pose)[0])


def test_a_variant_database_file_keeps_its_descriptor(dbs, tmp_path, monkeypatch):
    plain, toy = dbs
    back = load_database(save_database(toy, tmp_path / "toy.npz"))
    assert type(back.descriptor) is type(toy.descriptor) and torch.equal(back.descriptors, toy.descriptors)
    assert "descriptor" not in load_database(save_database(plain, tmp_path / "plain.npz")).info
    monkeypatch.delitem(DESCRIPTORS, "toy-log-arp")  # a process that has not imported the plugin
    with pytest.raises(DatabaseError, match="toy-log-arp"):
        load_database(tmp_path / "toy.npz")


def test_an_unknown_descriptor_name_is_an_error_before_any_work():
    load_plugins([TOY])
    with pytest.raises(ValueError, match="unknown descriptor 'nope'.*toy-log-arp"):
        build_database(tiny_config(), descriptor="nope")
