"""The sketching interface's presets, read from a config file (``presets.yaml`` beside this
module by default; ``python app.py --presets FILE`` for others): canvas size, hints per
stroke, the fitting methods offered, the budget slider, depth alternatives, refinement counts.
"""

from __future__ import annotations

import dataclasses
import functools
import os
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path

from ..config import from_dict, read_document
from ..errors import ConfigError
from ..fitting.fitter import FitSettings
from ..plugins import load_plugins
from ..refine.pipeline import RefineConfig
from ..refine.registry import METHODS, method_stages
from ..render.frames import DEFAULT_CANVAS_PX


#: the most hints per stroke a page may ask for (each is drawn as a shadow)
MAX_TOP_K = 200
#: the most depth alternatives offered after a fit
MAX_ALTERNATIVES = 16


@dataclass(frozen=True)
class UIPresets:
    """See ``presets.yaml`` for the values the app starts with.

    Attributes:
        canvas_px: the canvas is ``canvas_px`` x ``canvas_px`` pixels.
        top_k: hints per stroke.
        methods: the refinement methods offered, the first the default unless ``method`` says.
        method: the method selected at start.
        budget_s, budget_min_s, budget_max_s, budget_step_s: the refinement budget slider.
        alternatives: depth alternatives offered after a fit (the fitted pose counts).
        seed: the refinement's seed.
        refine: the refinement settings (the budget ends the search first).
        plugins: modules or ``.py`` files imported first (:func:`~sketchfit.plugins.load_plugins`;
            in the fitting processes too): stages of one's own that ``methods`` may name.
    """

    canvas_px: int = DEFAULT_CANVAS_PX
    top_k: int = 20
    methods: tuple[str, ...] = tuple(METHODS)
    method: str = "pso+grad"
    budget_s: float = 1.0
    budget_min_s: float = 0.2
    budget_max_s: float = 5.0
    budget_step_s: float = 0.1
    alternatives: int = 4
    seed: int = 0
    refine: RefineConfig = field(default_factory=RefineConfig)
    plugins: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        if not isinstance(self.plugins, tuple) or not all(isinstance(m, str) for m in self.plugins):
            raise ValueError(f"plugins must be a list of module names or .py files, got {self.plugins!r}")
        load_plugins(self.plugins)  # the stages they register are read below
        if not 64 <= self.canvas_px <= 4096:
            raise ValueError(f"canvas_px must lie in 64 .. 4096, got {self.canvas_px}")
        if not self.methods:
            raise ValueError(f"methods must be some of {', '.join(METHODS)}, got {list(self.methods)}")
        for m in self.methods:
            try:
                method_stages(m)  # a registered method or stages joined by +
            except ValueError as e:
                raise ValueError(f"methods: {e}") from None
        if self.method not in self.methods:
            raise ValueError(f"method {self.method!r} is not among methods {list(self.methods)}")
        if not 0 < self.budget_min_s <= self.budget_s <= self.budget_max_s or not self.budget_step_s > 0:
            raise ValueError("the budget slider needs 0 < budget_min_s <= budget_s <= budget_max_s and a step > 0")
        if isinstance(self.top_k, bool) or not isinstance(self.top_k, int) or not 1 <= self.top_k <= MAX_TOP_K:
            raise ValueError(f"top_k must be a whole number from 1 to {MAX_TOP_K}, got {self.top_k!r}")
        if isinstance(self.alternatives, bool) or not isinstance(self.alternatives, int) \
                or not 0 <= self.alternatives <= MAX_ALTERNATIVES:
            raise ValueError(f"alternatives must be a whole number from 0 to {MAX_ALTERNATIVES}, got {self.alternatives!r}")
        # every method offered must be able to run: what would fail at the first fit fails now
        if any("pso" in m for m in self.methods) and self.refine.pso.particles < 1:
            raise ValueError(f"refine.pso.particles must be at least 1 when pso is offered, got {self.refine.pso.particles}")
        if any("grad" in m for m in self.methods) and self.refine.polish.steps < 1:
            raise ValueError(f"refine.polish.steps must be at least 1 when grad is offered, got {self.refine.polish.steps}")
        for m in self.methods:
            self.fit_settings(m, self.budget_s)  # FitSettings' own checks (seed, ...)

    def fit_settings(self, method: str, budget_s: float | None, alternatives: int | None = None) -> FitSettings:
        """The fitting settings of one fit from the page (``budget_s`` None: the counts decide)."""
        return FitSettings(method=method, seed=self.seed, top_k=self.top_k, time_budget_s=budget_s,
                           alternatives=self.alternatives if alternatives is None else alternatives,
                           refine=self.refine, plugins=self.plugins)

    def replace(self, **changes) -> UIPresets:
        return dataclasses.replace(self, **changes)


@functools.cache
def default_presets() -> UIPresets:
    """The presets shipped with the package (``presets.yaml``)."""
    with resources.as_file(resources.files("sketchfit.ui") / "presets.yaml") as p:
        return load_presets(p)


def load_presets(path: str | Path) -> UIPresets:
    """Read presets strictly (an unknown key is an error naming it); ``.py`` plugin files are
    relative to the presets file."""
    doc = read_document(path)
    if isinstance(doc.get("plugins"), list):
        base = Path(path).resolve().parent
        doc["plugins"] = [os.path.normpath(base / m) if isinstance(m, str) and m.endswith(".py") and not Path(m).is_absolute()
                          else m for m in doc["plugins"]]
    try:
        return from_dict(UIPresets, doc)
    except ConfigError as e:
        raise ConfigError(f"{path}: {e}") from None
