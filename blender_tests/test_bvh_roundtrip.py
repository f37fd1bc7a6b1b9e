"""BVH out is BVH in: the input's axes, units, joints, channels and frame time (blender/bvh.py).

Files are compared, not keypoints: one clip of each family in ../shared/data (Bandai Namco
dataset-1 and dataset-2, CMU on the iClone skeleton) is imported with Blender's importer and
written again, by ``export_bvh`` directly and by ``refit_batch.py --bvh ... --bvh-out`` with no
edit (a re-fit); skipped without the data.
"""

from __future__ import annotations

import subprocess
import sys
import tarfile

import numpy as np
import pytest

from helpers import DATA_DIR, ROOT, import_bvh

FAMILIES = (("bandai-namco.tar.xz", "dataset-1_"), ("bandai-namco.tar.xz", "dataset-2_"), ("cmu-iclone.tar.xz", ""))


@pytest.fixture(scope="module")
def family_clips(tmp_path_factory) -> list:
    """The first clip of each family in its archive (one pass over each archive)."""
    out, folder = [], tmp_path_factory.mktemp("families")
    for archive in dict.fromkeys(a for a, _ in FAMILIES):
        path = DATA_DIR / archive
        if not path.exists():
            pytest.skip(f"no {path}")
        wanted = [p for a, p in FAMILIES if a == archive]
        with tarfile.open(path, "r:xz") as tf:
            for member in tf:
                name = member.name.rsplit("/", 1)[-1]
                match = next((p for p in wanted if name.endswith(".bvh") and name.startswith(p)), None)
                if match is not None:
                    (folder / name).write_bytes(tf.extractfile(member).read())
                    out.append(folder / name)
                    wanted.remove(match)
                if not wanted:
                    break
    return out


def _parts(path):
    """(header up to MOTION, Frames and Frame Time lines, motion rows, channel names per joint)."""
    text = path.read_text()
    head, _, motion = text.partition("MOTION")
    lines = motion.strip().splitlines()
    rows = np.array([[float(v) for v in ln.split()] for ln in lines[2:] if ln.strip()])
    channels = [ln.split()[2:] for ln in head.splitlines() if ln.split()[:1] == ["CHANNELS"]]
    return head.strip(), [" ".join(ln.split()) for ln in lines[:2]], rows, channels


def _rotations(rows, channels):
    """(T, J, 3, 3) every joint's rotation from its Euler channels, in their order."""
    from refit_addon.core.rotations import euler_to_matrix_numpy

    out, col = [], 0
    for names in channels:
        idx = [i for i, n in enumerate(names) if n.endswith("rotation")]
        out.append(euler_to_matrix_numpy(np.radians(rows[:, [col + i for i in idx]]),
                                         "".join(names[i][0] for i in idx)))
        col += len(names)
    return np.stack(out, axis=1)


def _compare(source, written):
    """The header, frame count and time exactly; positions and rotations: how far apart."""
    head, timing, rows, channels = _parts(source)
    head2, timing2, rows2, channels2 = _parts(written)
    assert head2 == head and timing2 == timing and channels2 == channels and rows2.shape == rows.shape
    position = np.concatenate([[n.endswith("position") for n in names] for names in channels])
    a, b = _rotations(rows, channels), _rotations(rows2, channels)
    cos = (np.trace(np.swapaxes(a, -1, -2) @ b, axis1=-2, axis2=-1) - 1) / 2
    angle = np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))
    return np.abs(rows2[:, position] - rows[:, position]).max(initial=0.0), angle


def test_an_imported_bvh_is_written_back_as_it_was(refit, family_clips, tmp_path):
    """Importer then ``export_bvh``: the same file within rounding. Rotations are compared as
    rotations (an Euler triple has two spellings); the largest gap, 0.4 degrees, is a twist
    bone at a gimbal-locked pose, where Blender's float32 exporter loses digits."""
    import bpy

    from refit_addon.blender.bvh import export_bvh

    for clip in family_clips:
        bpy.ops.wm.read_homefile(use_empty=True)
        obj = import_bvh(clip)
        out = tmp_path / clip.name
        frames = tuple(int(round(f)) for f in obj.animation_data.action.frame_range)
        export_bvh(obj, obj.animation_data.action, out, scale=100.0, frames=frames, like=clip)
        positions, angle = _compare(clip, out)
        assert positions < 1e-3, clip.name                                  # file units (cm)
        assert np.mean(angle < 0.01) > 0.999 and angle.max() < 0.5, (clip.name, angle.max())


def test_the_batch_round_trip_without_an_edit_gives_the_input_back(refit, family_clips, tmp_path):
    """``refit_batch.py --bvh in --bvh-out out`` with no edit re-fits the rig: the same header,
    channels, frames and frame time; the motion within the fit (a few hundredths of a cm, under
    half a degree). Not Blender's Z up: imported again the character stands."""
    clip = family_clips[0]
    out = tmp_path / "out.bvh"
    done = subprocess.run([sys.executable, str(ROOT / "scripts" / "refit_batch.py"), "--bvh", str(clip),
                           "--bvh-out", str(out)], capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    positions, angle = _compare(clip, out)
    assert positions < 0.5 and angle.max() < 0.5, (positions, angle.max())
