"""The Descriptor object: the same numbers as the functions it wraps (bit for bit), its layout,
its registry, and bad input."""

from __future__ import annotations

import dataclasses
import math

import pytest
import torch

from sketchfit.core.kinematics import forward_kinematics_euler
from sketchfit.core.pose import pose_limits
from sketchfit.descriptor import (DESCRIPTORS, ARPConfig, Descriptor, as_descriptor, descriptor_for, normalize,
                                  register_descriptor)
from sketchfit.descriptor.describe import pose_descriptors
from sketchfit.descriptor.softbin import arp_from_polylines, arp_from_segments
from sketchfit.render.frames import ImageFrame
from sketchfit.render.sticks import segment_parts, stick_segments
from sketchfit.render.views import fixed_views

FRAME = ImageFrame()


def random_joints(n: int, seed: int, dtype=torch.float64) -> torch.Tensor:
    """``(n, 16, 3)`` joints of seeded random poses within the joint limits."""
    lo, hi = pose_limits(dtype)
    g = torch.Generator().manual_seed(seed)
    return forward_kinematics_euler(lo + (hi - lo) * torch.rand(n, 16, 3, generator=g, dtype=dtype))


def stroke(seed: int, n: int = 40, dtype=torch.float64) -> torch.Tensor:
    """A seeded wiggly ``(n, 2)`` polyline near the canvas centre."""
    g = torch.Generator().manual_seed(seed)
    return 360.0 + torch.cumsum(torch.randn(n, 2, generator=g, dtype=dtype) * 12.0, 0)


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
@pytest.mark.parametrize("radius", [150.0, torch.tensor([120.0, 150.0, 190.0], dtype=torch.float64)])
def test_describe_polylines_is_the_combined_call_bit_for_bit(dtype, radius):
    d = Descriptor()
    lines = [stroke(1, dtype=dtype), stroke(2, 25, dtype=dtype)]
    old = normalize(arp_from_polylines(lines, d.arp, (360.0, 350.0), radius, canvas_px=720.0))
    new = d.describe_polylines(lines, (360.0, 350.0), radius, 720.0)
    assert new.dtype == old.dtype and torch.equal(new, old)


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_describe_segments_is_the_combined_call_bit_for_bit(dtype):
    d = Descriptor(ARPConfig(samples_per_segment=7))
    px = FRAME.centre_px[0] + 80.0 * random_joints(6, 3, dtype)[..., :2]
    seg = stick_segments(px)
    old = normalize(arp_from_segments(seg, d.arp, FRAME.centre_px, FRAME.radius_px, segment_parts(), 7))
    new = d.describe_segments(seg, FRAME.centre_px, FRAME.radius_px, segment_parts(), 7)
    assert new.shape == (6, 7, d.length) and torch.equal(new, old)
    assert torch.equal(d.describe_segments(seg, FRAME.centre_px, FRAME.radius_px),
                       normalize(arp_from_segments(seg, d.arp, FRAME.centre_px, FRAME.radius_px)))
    # the objective keeps the drawn parts after normalising (it normalised after picking them):
    # each row is normalised alone, so the order does not change a bit
    for parts in ([0, 2, 5], [6], [0, 1, 2, 3, 4, 5, 6]):
        picked = normalize(arp_from_segments(seg, d.arp, FRAME.centre_px, FRAME.radius_px, segment_parts(), 7)[:, parts])
        assert torch.equal(new[:, parts], picked)


@pytest.mark.parametrize("heading", [True, False])
def test_describe_poses_is_the_database_build_s_combined_call_bit_for_bit(heading):
    d = Descriptor()
    joints = random_joints(5, 4).float()
    views = fixed_views(3, (0.0, 20.0))
    new = d.describe_poses(joints, views, FRAME, heading=heading)
    if heading:
        assert torch.equal(new, normalize(pose_descriptors(joints, views, d.arp, FRAME)))
    assert new.shape == (5, 6, 8, d.length) and new.dtype == torch.float32
    assert torch.allclose(new.norm(dim=-1), torch.ones(()), atol=1e-5)  # normalised, the whole body too


def test_the_layout_is_the_arp_s():
    assert (Descriptor().length, Descriptor().bins, Descriptor.name) == (540, (18, 30), "arp")
    d = Descriptor(ARPConfig(radial=4, angular=6))
    assert (d.length, d.bins) == (24, (4, 6))
    assert d.describe_polylines([stroke(5)], (360.0, 360.0), 150.0).shape == (24,)
    assert d.describe_poses(random_joints(2, 1), fixed_views(2, (0.0,))).shape == (2, 2, 8, 24)


def test_sampled_for_fixes_the_samples_so_a_pose_describes_alike_in_any_batch():
    d = Descriptor().sampled_for(0.5)
    k = math.ceil(0.5 / (d.arp.sample_spacing * d.arp.sigma_px(1.0)))
    assert d.arp.samples_per_segment == k and type(d) is Descriptor
    assert Descriptor().sampled_for(0.0).arp.samples_per_segment == 1
    seg = stick_segments(FRAME.centre_px[0] + 60.0 * random_joints(4, 8)[..., :2])
    alone = d.describe_segments(seg[:1], FRAME.centre_px, FRAME.radius_px, segment_parts(), 7)
    batch = d.describe_segments(seg, FRAME.centre_px, FRAME.radius_px, segment_parts(), 7)
    assert torch.allclose(alone[0], batch[0], atol=1e-12)


def test_the_registry_gives_the_class_a_name_stands_for():
    arp = ARPConfig(radial=6, angular=8)
    assert DESCRIPTORS["arp"] is Descriptor
    assert descriptor_for("arp", arp) == Descriptor(arp)
    assert as_descriptor(arp) == Descriptor(arp) and as_descriptor(None) == Descriptor()
    d = Descriptor(arp)
    assert as_descriptor(d) is d


@dataclasses.dataclass(frozen=True)
class _Short(Descriptor):
    """A broken variant: its rows are shorter than its length says."""

    name = "test-short"

    def normalize(self, desc):
        return normalize(desc)[..., :-1]


def test_bad_input_and_bad_variants_are_value_errors():
    d = Descriptor()
    with pytest.raises(ValueError, match="ARPConfig"):
        Descriptor("18x30")
    with pytest.raises(ValueError, match="no polylines"):
        d.describe_polylines([], (360.0, 360.0), 150.0)
    with pytest.raises(ValueError, match="at least 2 points"):
        d.describe_polylines([torch.zeros(1, 2)], (360.0, 360.0), 150.0)
    with pytest.raises(ValueError, match=r"\(B, S, 2, 2\)"):
        d.describe_segments(torch.zeros(3, 2, 2), (240.0, 240.0), 240.0)
    with pytest.raises(ValueError, match="radius must be positive"):
        d.describe_segments(torch.zeros(1, 3, 2, 2), (240.0, 240.0), 0.0)
    with pytest.raises(ValueError, match=r"\(B, 16, 3\)"):
        d.describe_poses(torch.zeros(2, 15, 3), fixed_views(2, (0.0,)))
    with pytest.raises(ValueError, match="finite length"):
        d.sampled_for(math.nan)
    with pytest.raises(ValueError, match="unknown descriptor 'nope'.*arp"):
        descriptor_for("nope")
    with pytest.raises(ValueError, match="Descriptor or an ARPConfig"):
        as_descriptor(540)
    with pytest.raises(ValueError, match="rows of 539 values; its length is 540"):
        _Short().describe_polylines([stroke(3)], (360.0, 360.0), 150.0)


def test_registering_checks_the_class_and_its_name(monkeypatch):
    monkeypatch.setattr("sketchfit.descriptor.descriptor.DESCRIPTORS", dict(DESCRIPTORS))
    from sketchfit.descriptor import descriptor as mod

    assert register_descriptor(_Short) is _Short and mod.DESCRIPTORS["test-short"] is _Short
    register_descriptor(_Short)  # the same class again
    with pytest.raises(ValueError, match="taken"):
        register_descriptor(dataclasses.make_dataclass("Other", [], bases=(Descriptor,), frozen=True,
                                                       namespace={"name": "test-short"}))
    with pytest.raises(ValueError, match="subclass of Descriptor"):
        register_descriptor(ARPConfig)
    with pytest.raises(ValueError, match="without spaces"):
        register_descriptor(dataclasses.make_dataclass("Spaced", [], bases=(Descriptor,), frozen=True,
                                                       namespace={"name": "two words"}))
    assert "test-short" not in DESCRIPTORS  # the package's table is left as it was
