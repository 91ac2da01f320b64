"""Start the sketchfit UI: ``python app.py``.

The Gradio sketchpad is not built yet; until it lands this checks that the embedded
default data (the DeepMimic clips inside pybullet) is readable and says so.
"""

from __future__ import annotations

import sys


def main() -> int:
    from sketchfit.io import default_clip_paths, load_motion

    clips = [load_motion(p) for p in default_clip_paths()]
    frames = sum(c.num_frames for c in clips)
    print(f"sketchfit: default data ready: {len(clips)} DeepMimic clips, {frames} frames.")
    print("sketchfit: the sketching UI is not built yet; try `sketchfit inspect FILE --sheet out.png`.")
    return 0


if __name__ == "__main__":
    sys.exit(main())
