"""Plugins: modules written outside the package that extend one of its tables when imported
(a refinement stage, :func:`sketchfit.refine.registry.register_stage`; a mocap reader,
:func:`sketchfit.mocap.load.register_reader`; a descriptor variant,
:func:`sketchfit.descriptor.register_descriptor`). ``--plugin MODULE`` on the command line and
``plugins:`` in a fitting or database build config name them; :func:`load_plugins` imports
them, in every worker process too.

A plugin imports what it registers into from the package (``from sketchfit.mocap import
register_reader``); this module imports nothing of the package's, so every folder may use it.
"""

from __future__ import annotations

import hashlib
import importlib
import importlib.util
import sys
from collections.abc import Sequence
from pathlib import Path

__all__ = ["load_plugins"]


def load_plugins(modules: Sequence[str]) -> None:
    """Import the modules that register stages or mocap readers: module names (``mylab.stages``)
    or Python files (``stages.py``, imported once per process by their absolute path). A
    module that cannot be imported is an error naming it."""
    for m in modules:
        try:
            if m.endswith(".py"):
                _import_file(Path(m).resolve())
            else:
                importlib.import_module(m)
        except Exception as e:  # noqa: BLE001 - any failure of the user's module, said in one line
            raise ValueError(f"plugin {m!r} could not be imported: {type(e).__name__}: {e}") from None


def _import_file(path: Path) -> None:
    """Import a ``.py`` file once per process, under a name made from its absolute path."""
    name = "sketchfit_plugin_" + hashlib.sha1(str(path).encode()).hexdigest()[:12]
    if name in sys.modules:
        return
    spec = importlib.util.spec_from_file_location(name, path)
    if spec is None or not path.is_file():
        raise FileNotFoundError(f"no such file: {path}")
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    try:
        spec.loader.exec_module(module)
    except BaseException:
        del sys.modules[name]
        raise
