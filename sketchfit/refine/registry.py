"""The refinement stages and methods by name: what the CLI, fitting configs, the UI's presets
and the report read, and what a researcher extends from outside the package.

A stage is a frozen dataclass of its settings, callable as :class:`~sketchfit.refine.stage.Stage`,
with a ``name``. :func:`register_stage` makes it known by that name::

    from dataclasses import dataclass
    from sketchfit.refine import register_stage

    @register_stage
    @dataclass(frozen=True)
    class Anneal:
        steps: int = 100
        name = "anneal"
        def __call__(self, objective, seeds, free, generator, budget_s): ...

after which ``method: anneal``, ``method: pso+anneal`` or ``method: [pso, anneal]`` run it
through :class:`~sketchfit.fitting.fitter.FitSettings`, ``sketchfit fit --method`` (with
``--plugin MODULE`` or a config's ``plugins:`` naming the module that registers it) and batch
fits; its settings come from ``refine.stage_settings.anneal`` (defaults where absent).

A method is a name for a tuple of stage names (:data:`METHODS`; :func:`register_method` adds
one); a name spelled ``a+b`` is the stages ``a`` then ``b``; ``none`` is no stage.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

from ..plugins import load_plugins  # noqa: F401 - where stage plugins were first loaded from

#: stage name -> its settings class (the built-in ones are registered by their modules)
STAGES: dict[str, type] = {}

#: the named methods: the stages each runs, by stage name
METHODS: dict[str, tuple[str, ...]] = {"none": (), "pso": ("pso",), "grad": ("grad",), "pso+grad": ("pso", "grad")}

#: other spellings of built-in stage names
ALIASES = {"polish": "grad"}


def register_stage(cls: type, name: str | None = None) -> type:
    """Make stage class ``cls`` known by ``name`` (default: its ``name`` attribute) as a stage
    and as a one-stage method. Usable as a class decorator. A name already taken by another
    class is an error (registering the same class again is not)."""
    name = name or getattr(cls, "name", None)
    if not isinstance(name, str) or not name or "+" in name or name.strip() != name:
        raise ValueError(f"a stage needs a name without '+' or spaces, got {name!r}")
    if not dataclasses.is_dataclass(cls) or not callable(cls):
        raise ValueError(f"stage {name!r}: its settings must be a dataclass, got {cls!r}")
    if name in ALIASES or (name in STAGES and STAGES[name] is not cls):
        raise ValueError(f"stage name {name!r} is taken by {STAGES.get(name, ALIASES.get(name))!r}")
    STAGES[name] = cls
    METHODS.setdefault(name, (name,))
    return cls


def register_method(name: str, stages: Sequence[str]) -> None:
    """Name a sequence of registered stages as a method."""
    names = method_stages(list(stages))
    if name in METHODS and METHODS[name] != names:
        raise ValueError(f"method {name!r} is already {'+'.join(METHODS[name]) or 'none'}")
    METHODS[name] = names


def method_stages(method: str | Sequence[str]) -> tuple[str, ...]:
    """The stage names a method runs: a registered method's name, stage names joined by ``+``,
    or a list of stage names. An unknown name is an error that lists the known ones."""
    if isinstance(method, str):
        if method in METHODS:
            return METHODS[method]
        names = method.split("+")
    else:
        names = list(method)
    out = []
    for n in names:
        n = ALIASES.get(n, n)
        if not isinstance(n, str) or n not in STAGES:
            raise ValueError(f"method must be one of {', '.join(known_methods())} or stages joined by '+' "
                             f"(stages: {', '.join(sorted(STAGES))}), got {method!r}")
        out.append(n)
    return tuple(out)


def method_name(method: str | Sequence[str]) -> str:
    """The method as one string: its registered name, or its stages joined by ``+`` (``none``
    for no stage); checked (:func:`method_stages`)."""
    stages = method_stages(method)
    if isinstance(method, str) and method in METHODS:
        return method
    return "+".join(stages) or "none"


def known_methods() -> list[str]:
    """The registered methods' names."""
    return list(METHODS)
