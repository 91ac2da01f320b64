"""Watching a refinement while it runs, and stopping it: :class:`FitWatch`.

A live fit (the app's) wants the best pose so far several times a second and a Cancel
that keeps it. Neither needs the stages to know: :func:`~sketchfit.refine.pipeline.refine`
wraps the fitness every stage maximises in :class:`Watched`, which sees every batch of
poses a stage scores, keeps the best one (with the placement it was scored at), hands it
to :attr:`FitWatch.on_best` at most every :attr:`FitWatch.every_s` seconds, and raises
:class:`Stopped` at the next scoring after :meth:`FitWatch.stop`. ``refine`` catches that
and returns the best pose seen. Any stage a researcher writes is watched the same way.
"""

from __future__ import annotations

import dataclasses
import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import torch

from .stage import Objective, takes_placement


class Stopped(Exception):
    """Raised inside a watched fitness once a stop was asked for (caught by ``refine``)."""


@dataclass(frozen=True)
class Progress:
    """The best pose of a running fit, as handed to :attr:`FitWatch.on_best`.

    Attributes:
        pose: ``(16, 3)`` Euler angles; placement: ``(3,)`` or None (see
            :class:`~sketchfit.refine.stage.Seeds`).
        fitness: what the stages maximise; elapsed_s: seconds since the refinement began.
        evaluations: poses scored so far.
        joints_canvas: ``(16, 2)`` the pose on the sketch's canvas and score: its ARP score
            (filled in when handed to ``on_best``, where the refinement knows its objective).
    """

    pose: torch.Tensor
    placement: torch.Tensor | None
    fitness: float
    elapsed_s: float
    evaluations: int
    joints_canvas: np.ndarray | None = None
    score: float = math.nan


@dataclass(eq=False)
class FitWatch:
    """The watcher of one refinement (thread safe: :meth:`stop` may come from another thread).

    Attributes:
        on_best: called (in the refining thread) with a :class:`Progress` whenever the best
            pose improved and at least ``every_s`` passed since the last call; None: nobody.
        every_s: the least time between two calls of ``on_best``.
        describe: ``(pose, placement) -> (joints_canvas, score)``, set by ``refine`` from its
            objective: what ``on_best`` is told besides the pose.
        pause: called before every scoring (in the refining thread); it may wait, to let
            more urgent work run first (the app: other users' strokes). None: no pause.
    """

    on_best: Callable[[Progress], None] | None = None
    every_s: float = 0.15
    describe: Callable | None = None
    pause: Callable[[], None] | None = None
    _stop: threading.Event = field(default_factory=threading.Event, repr=False)
    best: Progress | None = field(default=None, repr=False)
    _t0: float = field(default_factory=time.perf_counter, repr=False)
    _last: float = field(default=-math.inf, repr=False)
    _reported: Progress | None = field(default=None, repr=False)
    _evals: int = field(default=0, repr=False)

    def stop(self) -> None:
        """Ask the refinement to stop at its next scoring; it keeps the best pose so far."""
        self._stop.set()

    @property
    def stopped(self) -> bool:
        return self._stop.is_set()

    @property
    def stop_event(self) -> threading.Event:
        """The event :meth:`stop` sets (to pass a stop on, e.g. to another process)."""
        return self._stop

    @property
    def evaluations(self) -> int:
        """Poses scored since :meth:`start`."""
        return self._evals

    def start(self) -> None:
        """Restart the clock and forget the best (``refine`` calls it as it begins)."""
        self._t0, self.best, self._last, self._reported, self._evals = time.perf_counter(), None, -math.inf, None, 0

    def seen(self, x: torch.Tensor, placement: torch.Tensor | None, f: torch.Tensor) -> None:
        """A batch of poses ``(B, 16, 3)`` and their fitness ``(B,)`` was scored."""
        fv = f.detach()
        self._evals += int(fv.numel())
        ok = torch.isfinite(fv)
        if bool(ok.any()):
            i = int(torch.where(ok, fv, torch.full_like(fv, -math.inf)).argmax())
            v = float(fv[i])
            if self.best is None or v > self.best.fitness:
                pl = None if placement is None else placement.detach().reshape(-1, placement.shape[-1])
                pl = None if pl is None else pl[i if pl.shape[0] > 1 else 0].clone()
                self.best = Progress(x.detach()[i].clone(), pl, v, time.perf_counter() - self._t0, self._evals)
        self.report()

    def report(self, force: bool = False) -> None:
        """Hand the best pose to ``on_best`` if it is new and the interval has passed (or ``force``)."""
        now = time.perf_counter()
        if self.on_best is None or self.best is None or self.best is self._reported:
            return
        if force or now - self._last >= self.every_s:
            self._last, self._reported = now, self.best
            b = self.best
            if self.describe is not None:
                with torch.no_grad():
                    canvas, score = self.describe(b.pose, b.placement)
                b = dataclasses.replace(b, joints_canvas=canvas, score=score)
            self.on_best(b)


@dataclass(frozen=True, eq=False)
class Watched(Objective):
    """A fitness that tells a :class:`FitWatch` what it scored (see the module docstring);
    it scores exactly as the fitness it wraps (an :class:`~sketchfit.refine.stage.Objective`
    that takes a placement), and forwards the other methods to it."""

    fitness: Objective
    watch: FitWatch

    @property
    def takes_placement(self) -> bool:
        """The wrapped fitness's (:func:`~sketchfit.refine.stage.takes_placement`)."""
        return takes_placement(self.fitness)

    def __call__(self, x: torch.Tensor, placement: torch.Tensor | None = None) -> torch.Tensor:
        if self.watch.pause is not None:
            self.watch.pause()
        if self.watch.stopped:
            raise Stopped()
        f = self.fitness(x, placement)
        self.watch.seen(x, placement, f)
        return f

    def __getattr__(self, name: str):
        if name.startswith("__"):
            raise AttributeError(name)
        return getattr(self.fitness, name)
