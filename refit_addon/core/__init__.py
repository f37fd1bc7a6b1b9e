"""ReFit's Blender-free core: keypoints, skeletons, rig maps, pose fitting and the editing engine.

``edit_keypoints`` (core/engine.py) is the stable engine API scripts and the add-on call. It
is imported on first use, so importing the light modules (keypoints, rig maps) stays cheap.
"""

from pathlib import Path

#: The shipped checkpoints and their model cards.
WEIGHTS_DIR = Path(__file__).resolve().parents[1] / "weights"


def __getattr__(name):
    if name == "edit_keypoints":
        from .engine import edit_keypoints

        return edit_keypoints
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
