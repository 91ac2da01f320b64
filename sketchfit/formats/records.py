"""The records of DESIGN.md's contracts, in one file: frozen dataclasses with ``to_json`` / ``from_json``.

* :class:`Candidate`: one retrieved database entry (the result file's ``candidates``).
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Candidate:
    """One retrieved database entry, and where it sits on the sketch's canvas.

    Attributes:
        entry: the database row; pose_id: its pose; clip, frame: where the pose comes
            from; mirrored: the pose is a mirror image; yaw_deg, pitch_deg: its view.
        score: its partial-matching score D after the strokes so far.
        scale: sketch pixels per database image pixel at which it was compared.
        centre: the canvas pixel where its pelvis sits (the sketch's centre).
    """

    entry: int
    pose_id: int
    clip: str
    frame: int
    mirrored: bool
    yaw_deg: float
    pitch_deg: float
    score: float
    scale: float
    centre: tuple[float, float] = (0.0, 0.0)

    def to_json(self) -> dict:
        """The result file's candidate record."""
        return {"pose_id": self.pose_id, "entry": self.entry, "clip": self.clip, "frame": self.frame,
                "mirrored": self.mirrored, "view": {"yaw_deg": self.yaw_deg, "pitch_deg": self.pitch_deg},
                "score": self.score, "scale": self.scale, "centre_px": list(self.centre)}
