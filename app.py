"""Start the sketchfit sketching interface: ``python app.py [--host 127.0.0.1] [--port N] [--database FILE]``.

Binds to 127.0.0.1 unless ``--host`` says otherwise; builds the default database into
the user cache on the first run (with a progress bar).
"""

from __future__ import annotations

from sketchfit.ui.app import main

if __name__ == "__main__":
    main()
