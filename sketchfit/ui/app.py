"""The Gradio sketching interface (``python app.py``): hints while you draw, then fit.

:func:`main` parses the command line, loads the database and the presets and serves
:func:`sketchfit.ui.layout.build_app`. The app binds to 127.0.0.1, never opens a share
link and sends no analytics; what it writes goes into one temporary folder, removed when it
ends (:func:`own_temp_root`); it reads no request body over
:data:`~sketchfit.ui.limits.MAX_REQUEST_BYTES` (:mod:`sketchfit.ui.limits`).
"""

from __future__ import annotations

import argparse
import os
import re
import shutil
import signal
import sys
import tempfile
from pathlib import Path

from ..database.table import PoseDatabase
from ..plugins import load_plugins
from ..progress import progress_bar
from .layout import build_app
from .presets import UIPresets, default_presets, load_presets


def read_auth(path: str | Path) -> list[tuple[str, str]]:
    """``user:password`` lines of a file (blank lines and ``#`` comments skipped) for Gradio's
    login (``auth=``).

    Raises:
        SketchfitError: the file does not read, a line is not ``user:password``, no user.
    """
    from ..errors import SketchfitError

    try:
        lines = Path(path).read_text(encoding="utf-8").splitlines()
    except (OSError, UnicodeDecodeError) as e:
        raise SketchfitError(f"{path}: cannot read the login file: {e}") from None
    users = []
    for n, line in enumerate(lines, 1):
        line = line.strip()
        if not line or line.startswith("#"):
            continue
        user, sep, password = line.partition(":")
        if not sep or not user or not password:
            raise SketchfitError(f"{path}:{n}: expected user:password")
        users.append((user, password))
    if not users:
        raise SketchfitError(f"{path}: no user:password line")
    return users


#: the C allocator's arenas the server may use (glibc's default: 8 per core)
MALLOC_ARENAS = 2


def bound_malloc_arenas(n: int = MALLOC_ARENAS) -> bool:
    """Cap glibc's malloc arenas for the threads started from now on (``mallopt(M_ARENA_MAX)``;
    what ``MALLOC_ARENA_MAX`` does at a process's start). The server runs dozens of threads
    (Gradio's, anyio's, the fits'); each may get an arena of its own, which keeps the pages of
    the tensors freed in it resident. Measured (``scripts/soak_app.py``, 50 pages, 2 cores): the
    server's memory grew 1,248 -> 1,331 MiB in 10 minutes without the cap, and stayed at
    1,077-1,080 MiB from the second to the fifth minute with it. False where the C library is
    not glibc (nothing done)."""
    import ctypes
    import ctypes.util

    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        return bool(libc.mallopt(-8, int(n)))  # M_ARENA_MAX
    except (OSError, AttributeError):
        return False


def launch(db: PoseDatabase, host: str = "127.0.0.1", port: int | None = None, block: bool = True,
           presets: UIPresets | None = None, fit_procs: int = 2, auth: list[tuple[str, str]] | None = None):
    import sys

    # threads hand the interpreter over every 1 ms instead of 5: a page call waiting behind a
    # running fit (or another user's call) waits less at each of its Python steps
    sys.setswitchinterval(0.001)
    bound_malloc_arenas()  # before the server's threads start: its memory levels off
    from starlette.middleware import Middleware

    from .limits import BodyLimit

    demo = build_app(db, presets or default_presets(), fit_procs)
    demo.launch(server_name=host, server_port=port, share=False, ssr_mode=False, max_file_size="2mb",
                prevent_thread_lock=not block, show_error=True, quiet=not block, auth=auth,
                app_kwargs={"middleware": [Middleware(BodyLimit)]})  # every request body bounded
    return demo


def own_temp_root() -> Path:
    """A temporary folder for everything this app process writes (the downloads, the 3D view's
    rest pose), removed when the app ends (:func:`main`; the fitting processes remove their own
    on the way out, :mod:`sketchfit.ui.fitproc`). Those of app processes that no longer run
    (killed without a chance to clean up) are removed first. (Not handed to the fitting
    processes as their ``TMPDIR``: a long temporary path makes multiprocessing's socket paths
    too long for ``AF_UNIX``.)"""
    base = Path(tempfile.gettempdir())
    for old in base.glob("sketchfit-app-*"):
        m = re.match(r"sketchfit-app-(\d+)-", old.name)
        if m and not _running(int(m.group(1))):
            shutil.rmtree(old, ignore_errors=True)
    root = Path(tempfile.mkdtemp(prefix=f"sketchfit-app-{os.getpid()}-", dir=base))
    tempfile.tempdir = str(root)
    return root


def _running(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # another user's process: running
        pass
    return True


def _stop(signum, frame):  # SIGTERM ends the app as Ctrl-C does: its temporary files go too
    raise KeyboardInterrupt


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description="The sketchfit sketching interface.")
    ap.add_argument("--host", default="127.0.0.1", help="address to bind (default 127.0.0.1: this machine only)")
    ap.add_argument("--port", type=int, default=None, help="port (default: Gradio's, 7860 or the next free one)")
    ap.add_argument("--database", default=None, help="a database file (default: the built-in one)")
    ap.add_argument("--auth-file", default=None,
                    help="a file of user:password lines: the page asks to log in (for an address others can reach)")
    ap.add_argument("--presets", default=None,
                    help="the page's presets, a YAML like sketchfit/ui/presets.yaml (canvas size, methods, budget)")
    ap.add_argument("--plugin", action="append", metavar="MODULE",
                    help="import a module or a .py file first (it may register refinement stages that the "
                         "presets' methods name); repeatable")
    args = ap.parse_args(argv)
    from ..database.store import default_database, default_database_path, load_database
    from ..threads import use_measured_threads

    use_measured_threads()  # hints 5x faster on a busy machine with one torch thread (threads.py)
    from ..errors import SketchfitError

    try:  # what is wrong with the presets or the database: one line, exit 2 (DESIGN.md's CLI rule)
        plugins = tuple(str(Path(m).resolve()) if m.endswith(".py") else m for m in args.plugin or ())
        load_plugins(plugins)  # before the presets: their methods may name the stages registered
        presets = load_presets(args.presets) if args.presets else default_presets()
        if plugins:
            presets = presets.replace(plugins=presets.plugins + plugins)  # the fitting processes import them
        auth = read_auth(args.auth_file) if args.auth_file else None
        db = load_database(args.database) if args.database else None
    except (SketchfitError, OSError, ValueError) as e:
        print(f"app.py: error: {e}", file=sys.stderr)
        raise SystemExit(2) from None
    if db is None:
        if not default_database_path().is_file():
            print(f"building the default database into {default_database_path()} (first run: 10-25 s)")
        db = default_database(progress=progress_bar())
    print(f"database: {db.num_entries:,} entries ({db.num_poses:,} poses)")
    root = own_temp_root()
    signal.signal(signal.SIGTERM, _stop)
    demo = None
    try:
        demo = launch(db, args.host, args.port, presets=presets, auth=auth)
    finally:
        shutil.rmtree(root, ignore_errors=True)
        if demo is not None:  # Gradio's cached copies of this app's downloads (they hold the user's sketches)
            from gradio.route_utils import delete_files_created_by_app

            delete_files_created_by_app(demo, None)
