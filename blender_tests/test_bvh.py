"""BVH reading and writing (refit_addon.core.bvh) and the shared clip loader (core.datasets).

Hand-written files pin exact numbers; the shared archives check that real clips land with
plausible heights, feet on the floor. Tests needing the archives skip when they are absent.
"""

from __future__ import annotations

import csv
import io
import itertools
import os
import tarfile
from pathlib import Path

import numpy as np
import pytest

from refit_addon.core import datasets
from refit_addon.core.bvh import BVH_TO_BLENDER, BvhMotion, check_bvh, read_bvh, read_frame_info, write_bvh
from refit_addon.core.rotations import euler_to_matrix, euler_to_matrix_numpy, matrix_to_euler
from refit_addon.core.skeleton import forward_kinematics, refit_body

DATA_DIR = Path(os.environ.get("REFIT_DATA", Path(__file__).resolve().parents[1].parent / "shared" / "data"))
ORDERS = ["".join(p) for p in itertools.permutations("XYZ")]

# Root rotated by Zrotation 90 then Xrotation 90 (R = Rz Rx), the leg by a local Zrotation 90.
HAND_BVH = """HIERARCHY
ROOT Hips
{
  OFFSET 0 100 0
  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation
  JOINT Chest
  {
    OFFSET 0 20 0
    CHANNELS 3 Zrotation Xrotation Yrotation
    End Site
    {
      OFFSET 0 30 0
    }
  }
  JOINT LeftUpLeg
  {
    OFFSET 10 0 0
    CHANNELS 3 Xrotation Yrotation Zrotation
    JOINT LeftFoot
    {
      OFFSET 0 -90 0
      CHANNELS 3 Xrotation Yrotation Zrotation
      End Site
      {
        OFFSET 0 0 10
      }
    }
  }
}
MOTION
Frames: 2
Frame Time: 0.04
0 100 0 0 0 0   0 0 0   0 0 0   0 0 0
5 100 -20 90 90 0   0 0 0   0 0 90   0 0 0
"""

# Worked by hand in BVH axes (cm), then (x, y, z) -> (x, -z, y) / 100.
HAND_WORLD = np.array([
    [[0.0, 0.0, 1.0], [0.0, 0.0, 1.2], [0.1, 0.0, 1.0], [0.1, 0.0, 0.1]],
    # Hips (5,100,-20); Chest: Rz Rx (0,20,0) = (0,0,20); LeftUpLeg: Rz Rx (10,0,0) = (0,10,0);
    # LeftFoot: Rz Rx Rz (0,-90,0) = (0,90,0) from the leg at (5,110,-20).
    [[0.05, 0.2, 1.0], [0.05, 0.0, 1.0], [0.05, 0.2, 1.1], [0.05, 0.2, 2.0]],
])


def _by_name(motion: BvhMotion, names) -> list[int]:
    return [motion.skeleton.index(n) for n in names]


def test_hand_written_file_gives_known_world_positions():
    motion = read_bvh(io.StringIO(HAND_BVH))
    assert motion.skeleton.names == ("Hips", "Chest", "LeftUpLeg", "LeftFoot")
    assert motion.fps == 25.0 and motion.n_frames == 2
    np.testing.assert_allclose(motion.skeleton.offsets, [[0, 0, 1.0], [0, 0, 0.2], [0.1, 0, 0], [0, 0, -0.9]],
                               atol=1e-12)
    rot, pos = motion.world_transforms()
    np.testing.assert_allclose(pos, HAND_WORLD, atol=1e-12)
    np.testing.assert_allclose(motion.end_sites["Chest"], [0, 0, 0.3], atol=1e-12)
    np.testing.assert_allclose(motion.end_sites["LeftFoot"], [0, -0.1, 0], atol=1e-12)  # +Z_bvh -> -Y
    # Root rotation Rz(90) Rx(90) in BVH axes, conjugated into Blender axes.
    rz_rx = euler_to_matrix(np.radians([90.0, 90.0]), "ZX")
    np.testing.assert_allclose(rot[1, 0], BVH_TO_BLENDER @ rz_rx @ BVH_TO_BLENDER.T, atol=1e-12)


def test_scale_parameter_and_auto_scale():
    assert np.allclose(read_bvh(io.StringIO(HAND_BVH), scale=1.0).skeleton.offsets[0], [0, 0, 100])
    small = HAND_BVH.replace("OFFSET 0 100 0", "OFFSET 0 1 0").replace("OFFSET 0 -90 0", "OFFSET 0 -0.9 0")
    small = small.replace("OFFSET 0 20 0", "OFFSET 0 0.2 0").replace("OFFSET 10 0 0", "OFFSET 0.1 0 0")
    assert np.allclose(read_bvh(io.StringIO(small)).skeleton.offsets[0], [0, 0, 1.0])  # already metres


def test_binary_file_objects_and_paths(tmp_path):
    path = tmp_path / "hand.bvh"
    path.write_text(HAND_BVH)
    from_path = read_bvh(path)
    from_bytes = read_bvh(io.BytesIO(HAND_BVH.encode()))
    np.testing.assert_array_equal(from_path.local_rotations, from_bytes.local_rotations)
    assert read_frame_info(path) == (2, 25.0)


@pytest.mark.parametrize("rotation_order", ["ZXY", "XYZ"])
def test_write_read_round_trip(tmp_path, rotation_order):
    motion = read_bvh(io.StringIO(HAND_BVH))
    path = tmp_path / "out.bvh"
    write_bvh(path, motion, rotation_order=rotation_order)
    back = read_bvh(path, root_position="absolute")
    assert back.skeleton.names == motion.skeleton.names and back.fps == motion.fps
    assert f"{rotation_order[0]}rotation {rotation_order[1]}rotation" in path.read_text()
    np.testing.assert_allclose(back.local_rotations, motion.local_rotations, atol=1e-7)
    np.testing.assert_allclose(back.local_translations, motion.local_translations, atol=1e-8)
    np.testing.assert_allclose(back.world_transforms()[1], HAND_WORLD, atol=1e-7)
    np.testing.assert_allclose(back.end_sites["LeftFoot"], motion.end_sites["LeftFoot"], atol=1e-8)


def test_from_pose_round_trip_matches_skeleton_fk():
    """A rig pose (not depth-first ordered) -> BVH text -> read: same world joints."""
    skeleton = refit_body()
    rng = np.random.default_rng(0)
    rotations = euler_to_matrix_numpy(rng.uniform(-1.2, 1.2, (5, len(skeleton), 3)), "XYZ")
    root = rng.normal(size=(5, 3))
    _, expected = forward_kinematics(skeleton, rotations, root)
    text = io.StringIO()
    write_bvh(text, BvhMotion.from_pose(skeleton, rotations, root, fps=30.0))
    back = read_bvh(io.StringIO(text.getvalue()), root_position="absolute")
    assert back.skeleton.names != skeleton.names  # written depth-first: reordered ...
    _, pos = back.world_transforms()
    np.testing.assert_allclose(pos[:, _by_name(back, skeleton.names)], expected, atol=1e-7)  # ... same joints


def test_only_moving_joints_get_position_channels():
    motion = read_bvh(io.StringIO(HAND_BVH))
    motion.local_translations[1, 2] += [0.0, 0.0, 0.05]  # LeftUpLeg stretches in frame 1
    text = io.StringIO()
    write_bvh(text, motion)
    channel_counts = [line.split()[1] for line in text.getvalue().splitlines() if "CHANNELS" in line]
    assert channel_counts == ["6", "3", "6", "3"]
    back = read_bvh(io.StringIO(text.getvalue()), root_position="absolute")
    np.testing.assert_allclose(back.local_translations, motion.local_translations, atol=1e-8)


@pytest.mark.parametrize("order", ORDERS)
def test_matrix_to_euler_inverts_euler_to_matrix(order):
    rng = np.random.default_rng(1)
    angles = rng.uniform(-3.0, 3.0, (200, 3))
    angles[:20, 1] = np.pi / 2  # gimbal lock
    matrices = euler_to_matrix(angles, order)
    np.testing.assert_allclose(euler_to_matrix(matrix_to_euler(matrices, order), order), matrices, atol=1e-12)
    np.testing.assert_allclose(euler_to_matrix_numpy(angles, order), matrices, atol=1e-12)


def _two_joint_bvh(position_order: str, rotation_order: str, position, angles_root, angles_child) -> str:
    pos_channels = " ".join(f"{a}position" for a in position_order)
    rot_channels = " ".join(f"{a}rotation" for a in rotation_order)
    values = [position["XYZ".index(a)] for a in position_order] + list(angles_root) + list(angles_child)
    return (f"HIERARCHY\nROOT Root\n{{\n OFFSET 0 0 0\n CHANNELS 6 {pos_channels} {rot_channels}\n"
            f" JOINT Tip\n {{\n  OFFSET 0 50 0\n  CHANNELS 3 {rot_channels}\n"
            f"  End Site\n  {{\n   OFFSET 0 10 0\n  }}\n }}\n}}\n"
            f"MOTION\nFrames: 1\nFrame Time: 0.0333333\n" + " ".join(f"{v:.10f}" for v in values) + "\n")


@pytest.mark.parametrize("rotation_order", ORDERS)
def test_any_channel_order(rotation_order):
    rng = np.random.default_rng(2)
    r_root, r_tip = euler_to_matrix_numpy(rng.uniform(-1.5, 1.5, (2, 3)), "XYZ")  # BVH axes
    position = np.array([12.0, 80.0, -30.0])
    text = _two_joint_bvh(rotation_order[::-1], rotation_order, position,
                          np.degrees(matrix_to_euler(r_root, rotation_order)),
                          np.degrees(matrix_to_euler(r_tip, rotation_order)))
    motion = read_bvh(io.StringIO(text), scale=0.01)
    c = BVH_TO_BLENDER
    np.testing.assert_allclose(motion.local_rotations[0], [c @ r_root @ c.T, c @ r_tip @ c.T], atol=1e-9)
    _, pos = motion.world_transforms()
    np.testing.assert_allclose(pos[0, 0], c @ position / 100, atol=1e-12)
    np.testing.assert_allclose(pos[0, 1], c @ (position + r_root @ [0, 50, 0]) / 100, atol=1e-9)


def _standing_bvh(root_offset_y: float, root_channel_y: float) -> str:
    """A 1 m tall stick figure whose root carries OFFSET y and position channel y."""
    return (f"HIERARCHY\nROOT Hip\n{{\n OFFSET 0 {root_offset_y} 0\n"
            " CHANNELS 6 Xposition Yposition Zposition Zrotation Yrotation Xrotation\n"
            " JOINT L_Foot\n {\n  OFFSET 10 -100 0\n  CHANNELS 3 Zrotation Yrotation Xrotation\n"
            "  End Site\n  {\n   OFFSET 0 0 10\n  }\n }\n}\n"
            f"MOTION\nFrames: 2\nFrame Time: 0.016667\n3 {root_channel_y} 0 0 0 0 0 0 0\n"
            f"4 {root_channel_y + 2} 0 0 0 0 0 0 0\n")


def test_root_position_relative_and_absolute():
    cmu_style = _standing_bvh(root_offset_y=100.0, root_channel_y=0.0)  # channels relative to OFFSET
    standard = _standing_bvh(root_offset_y=100.0, root_channel_y=100.0)  # channels replace OFFSET
    foot_heights = {}
    for name, text in (("cmu", cmu_style), ("standard", standard)):
        for mode in ("auto", "absolute", "relative"):
            motion = read_bvh(io.StringIO(text), root_position=mode)
            foot_heights[name, mode] = motion.world_transforms()[1][:, 1, 2]
    np.testing.assert_allclose(foot_heights["cmu", "relative"], [0.0, 0.02], atol=1e-12)
    np.testing.assert_allclose(foot_heights["cmu", "absolute"], [-1.0, -0.98], atol=1e-12)
    np.testing.assert_allclose(foot_heights["cmu", "auto"], foot_heights["cmu", "relative"])
    np.testing.assert_allclose(foot_heights["standard", "absolute"], [0.0, 0.02], atol=1e-12)
    np.testing.assert_allclose(foot_heights["standard", "auto"], foot_heights["standard", "absolute"])
    with pytest.raises(ValueError, match="root_position"):
        read_bvh(io.StringIO(standard), root_position="offset")


def test_drop_first_frame():
    motion = read_bvh(io.StringIO(_standing_bvh(100.0, 0.0)), drop_first_frame=True)
    assert motion.n_frames == 1
    np.testing.assert_allclose(motion.root_positions[0], [0.04, 0.0, 1.02], atol=1e-12)


def test_malformed_files_raise():
    with pytest.raises(ValueError, match="MOTION"):
        read_bvh(io.StringIO(HAND_BVH.split("MOTION")[0]))
    with pytest.raises(ValueError, match="declares 15 channels"):
        read_bvh(io.StringIO(HAND_BVH.replace("   0 0 0\n", "\n")))
    with pytest.raises(ValueError):  # ragged rows
        read_bvh(io.StringIO(HAND_BVH.replace("0 0 0   0 0 0   0 0 0\n5", "0 0 0   0 0 0\n5")))


# --------------------------------------------------------------------------------------------
# The clip loader on a fake unpacked folder (always runs) and on the shared archives.

def test_iter_clips_from_an_unpacked_folder(tmp_path):
    motion = read_bvh(io.StringIO(HAND_BVH))
    bandai = tmp_path / "bandai-namco" / "Bandai-Namco-Research-Motiondataset-1" / "data"
    bandai.mkdir(parents=True)
    write_bvh(bandai / "dataset-1_walk-back_not-confident_002.bvh", motion)
    (tmp_path / "cmu-iclone").mkdir()
    write_bvh(tmp_path / "cmu-iclone" / "005_01.bvh", motion)
    (tmp_path / "cmu-iclone" / "cmu_index.csv").write_text(
        '"Subject","Trial #","Motion Description","framerate","Frames 60fps","Status","Worked on by"\n'
        '5,1,"dance - pirouette",120,2,"Centered","x"\n')
    clips = list(datasets.iter_clips(tmp_path))
    assert [info.name for info, _ in clips] == ["dataset-1_walk-back_not-confident_002", "005_01"]
    (b_info, b_motion), (c_info, c_motion) = clips
    assert (b_info.content, b_info.style, b_info.take, b_info.description) == ("walk-back", "not-confident", 2,
                                                                                "walk-back not-confident")
    assert b_info.license == "CC BY-NC 4.0" and b_info.subject is None and b_info.n_frames == 2
    np.testing.assert_allclose(b_motion.world_transforms()[1], HAND_WORLD, atol=1e-7)
    assert (c_info.subject, c_info.trial, c_info.content, c_info.description) == (5, 1, "dance", "dance - pirouette")
    assert c_info.license == "CMU mocap terms" and c_info.n_frames == 1 == c_motion.n_frames  # frame 0 dropped
    assert datasets.list_clips(tmp_path, names=["005_01"]) == [c_info]
    with pytest.raises(FileNotFoundError):
        datasets.list_clips(tmp_path / "nowhere")


def _has_shared(dataset: str) -> bool:
    return (DATA_DIR / f"{dataset}.tar.xz").is_file() or (DATA_DIR / dataset).is_dir()


def _shared_file(member: str) -> bytes:
    """One file of the shared data, from the unpacked folder or streamed from its archive."""
    if (DATA_DIR / member).is_file():
        return (DATA_DIR / member).read_bytes()
    with tarfile.open(DATA_DIR / f"{member.split('/')[0]}.tar.xz", "r|xz") as tar:
        return next(tar.extractfile(m).read() for m in tar if m.name == member)


needs_data = pytest.mark.skipif(not all(_has_shared(d) for d in datasets.DATASETS),
                                reason=f"shared mocap data not found in {DATA_DIR} (set REFIT_DATA)")


def _heights(motion: BvhMotion, head: str, feet: list[str]) -> tuple[float, np.ndarray]:
    """Median head height and, per frame, the lowest foot joint's height."""
    _, pos = motion.world_transforms()
    return float(np.median(pos[:, motion.skeleton.index(head), 2])), pos[:, _by_name(motion, feet), 2].min(axis=1)


@needs_data
def test_real_bandai_clip():
    info, motion = next(datasets.iter_clips(DATA_DIR, datasets=("bandai-namco",)))
    assert info.dataset == "bandai-namco" and info.license == "CC BY-NC 4.0"
    assert info.name.startswith(f"dataset-1_{info.content}_{info.style}_") and info.fps == 30.0
    assert info.n_frames == motion.n_frames > 10 and len(motion.skeleton) == 22
    head, lowest_foot = _heights(motion, "Head", ["Foot_L", "Foot_R", "Toes_L", "Toes_R"])
    # Bandai's Head joint is the skull base (~1.38 m on its ~1.6 m skeleton), hence 1.3 not 1.4.
    assert 1.3 < head < 1.9
    assert -0.02 < lowest_foot.min() < 0.06 and np.median(lowest_foot) < 0.10


@needs_data
def test_real_cmu_clips():
    rows = csv.DictReader(io.StringIO(_shared_file("cmu-iclone/cmu_index.csv").decode()))
    index_frames = {(int(r["Subject"]), int(r["Trial #"])): int(r["Frames 60fps"]) for r in rows if r["Frames 60fps"]}

    listed = datasets.list_clips(DATA_DIR, datasets=("cmu-iclone",))
    assert len(listed) == 37 and {i.subject for i in listed} == {1, 5, 6}
    assert all(i.description and i.fps == 60.0 for i in listed)
    assert all(i.n_frames == index_frames[i.subject, i.trial] - 1 for i in listed)  # minus the dropped frame

    names, seen = ["005_01", "006_01"], []  # walks: feet on the floor most of the time
    for info, motion in datasets.iter_clips(DATA_DIR, datasets=("cmu-iclone",), names=names):
        assert info.description == "walk" and motion.n_frames == index_frames[info.subject, info.trial] - 1
        assert "CC_Base_L_Index1" in motion.skeleton.names and "CC_Base_L_Eye" in motion.skeleton.names
        head, lowest_foot = _heights(motion, "CC_Base_Head", ["CC_Base_L_Foot", "CC_Base_R_Foot",
                                                              "CC_Base_L_ToeBase", "CC_Base_R_ToeBase"])
        assert 1.4 < head < 1.9
        assert -0.02 < lowest_foot.min() < 0.08 and np.median(lowest_foot) < 0.12
        seen.append(info.name)
    assert sorted(seen) == names

    # The root quirk on a real file: read "absolute" (as Blender does) the clip sits ~1.05 m
    # too low; "auto" finds the relative reading.
    walk = _shared_file("cmu-iclone/005_01.bvh")
    absolute = read_bvh(io.BytesIO(walk), root_position="absolute")
    auto = read_bvh(io.BytesIO(walk))
    shift = auto.root_positions - absolute.root_positions
    np.testing.assert_allclose(shift, np.broadcast_to([0.0, 0.0, 1.05214226], shift.shape), atol=1e-6)


@pytest.mark.parametrize("change, words", [
    (lambda t: "", "the file is empty"),
    (lambda t: "\x00\xff garbage", "no MOTION"),
    (lambda t: t[:t.index("MOTION")], "no MOTION"),
    (lambda t: t.replace("Frames: 2", "Frames: 0"), "holds no motion"),
    (lambda t: t.replace("Frame Time: 0.04", "Frame Time: 0"), "must be a positive number"),
    (lambda t: t.replace("Frame Time: 0.04", "Frame Time: -0.04"), "must be a positive number"),
    (lambda t: t.replace("0 0 0   0 0 0\n5", "0 0 0   0 0 0 7\n5"), "line 33: 16 values, the hierarchy declares 15"),
    (lambda t: t.rstrip().rsplit("\n", 1)[0] + "\n", "Frames: 2, the file holds 1 frame rows"),
    (lambda t: t.replace("5 100 -20", "5 nan -20"), "line 34: not every value is a finite number"),
    (lambda t: t.replace("5 100 -20", "5 abc -20"), "line 34: not every value is a finite number"),
    (lambda t: t.replace("CHANNELS 3 Xrotation Yrotation Zrotation\n    JOINT", "CHANNELS 3 Xrotation Wrotation Zrotation\n    JOINT"),
     "the HIERARCHY does not parse"),
])
def test_a_corrupt_bvh_is_answered_in_one_line_saying_where(change, words):
    assert check_bvh(io.StringIO(HAND_BVH)) == (2, 25.0)
    with pytest.raises(ValueError, match=words) as err:
        check_bvh(io.StringIO(change(HAND_BVH)))
    assert "\n" not in str(err.value)


def test_every_shared_bvh_file_passes_the_check():
    """No false alarm: the check refuses none of the real files (about 30 s for all 3,113)."""
    archives = [DATA_DIR / name for name in ("bandai-namco.tar.xz", "cmu-iclone.tar.xz")]
    if not all(a.exists() for a in archives):
        pytest.skip(f"shared mocap not found in {DATA_DIR}")
    checked = 0
    for archive in archives:
        with tarfile.open(archive, "r:xz") as tf:
            for member in tf:
                if member.name.endswith(".bvh"):
                    frames, fps = check_bvh(io.BytesIO(tf.extractfile(member).read()))
                    assert frames >= 1 and fps > 0, member.name
                    checked += 1
    assert checked >= 3000
