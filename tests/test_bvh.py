"""BVH reader: parsing, forward kinematics, units, CMU conventions, pairs and malformed files.

The real-data tests need ../shared/data/cmu-mocap (the CMU cgspeed BVH files).
"""

from __future__ import annotations

import re

import numpy as np
import pytest

from pipeline import skeleton
from pipeline.body_frame import heading
from pipeline.errors import InputError
from pipeline.mocap.bvh import (
    CMU_SCALE,
    CMU_TO_CANONICAL,
    WRITTEN_SCALE,
    forward_kinematics,
    load_bvh,
    load_bvh_pair,
    read_bvh,
    resample,
    write_bvh,
)
from pipeline.mocap.synth import synthesize

STEMS = ("18_01", "18_02", "20_05", "21_05", "20_07", "21_07")
PAIRS = (("20_05", "21_05"), ("20_07", "21_07"))


@pytest.fixture(scope="module")
def cmu(shared_data):
    """Each CMU file parsed once: {stem: (clip, header frame count, all joints at 120 fps, canonical at 30 fps)}."""
    folder = shared_data / "cmu-mocap"
    out = {}
    for stem in STEMS:
        path = folder / f"{stem}.bvh"
        header = int(re.search(r"Frames:\s*(\d+)", path.read_text()).group(1))
        clip = read_bvh(path)
        full = load_bvh(path, fps=None, joints="all")
        canonical = load_bvh(path, fps=30.0)
        out[stem] = (clip, header, full, canonical)
    return out


@pytest.fixture(scope="module")
def pairs(shared_data):
    folder = shared_data / "cmu-mocap"
    return {a: load_bvh_pair(folder / f"{a}.bvh", folder / f"{b}.bvh") for a, b in PAIRS}


# --- the real CMU files ----------------------------------------------------------------------

@pytest.mark.needs_shared_data
@pytest.mark.parametrize("stem", STEMS)
def test_frame_counts_drop_the_reference_frame_and_resample(cmu, stem):
    clip, header, full, canonical = cmu[stem]
    assert clip.values.shape == (header, 96)
    assert clip.fps == 120.0
    assert full.frames == header - 1
    assert full.fps == 120.0
    # 120 -> 30 fps over (header - 2) / 120 seconds of motion.
    assert canonical.frames == (header - 2) // 4 + 1
    assert canonical.fps == 30.0
    # 120 / 30 is a whole number, so the 30 fps frames are every 4th source frame.
    all_canonical = load_bvh(clip.path, fps=None)
    np.testing.assert_allclose(canonical.positions, all_canonical.positions[::4], atol=1e-9)


@pytest.mark.needs_shared_data
@pytest.mark.parametrize("stem", STEMS)
def test_bones_are_rigid_over_frames(cmu, stem):
    clip, _, full, canonical = cmu[stem]
    parents = np.array(clip.hierarchy.parents)
    child = np.flatnonzero(parents >= 0)
    lengths = np.linalg.norm(full.positions[:, child] - full.positions[:, parents[child]], axis=-1)
    offsets = np.linalg.norm(clip.hierarchy.offsets[child], axis=-1) * CMU_SCALE
    np.testing.assert_allclose(lengths, np.broadcast_to(offsets, lengths.shape), atol=1e-9)
    # Canonical limb segments map onto single CMU bones: constant length.
    limbs = [(skeleton.INDEX[f"{side}_{a}"], skeleton.INDEX[f"{side}_{b}"])
             for side in ("left", "right") for a, b in (("shoulder", "elbow"), ("elbow", "wrist"), ("hip", "knee"), ("knee", "ankle"))]
    limb = np.linalg.norm(canonical.positions[:, [j for _, j in limbs]] - canonical.positions[:, [i for i, _ in limbs]], axis=-1)
    assert (limb.std(axis=0) / limb.mean(axis=0)).max() < 0.01


@pytest.mark.needs_shared_data
@pytest.mark.parametrize("stem", STEMS)
def test_units_are_metres_and_the_floor_is_near_zero(cmu, stem):
    _, _, full, canonical = cmu[stem]
    hip_height = np.median(skeleton.pelvis(canonical.positions)[:, 1])
    assert 0.8 < hip_height < 1.15
    stature = skeleton.height(canonical.positions)
    assert 1.45 < stature < 1.9  # the CMU Head End Site sits low: ~1.50-1.56 m (see docs/data.md)
    toes = full.positions[:, [full.joints.index("LeftToeBase_End"), full.joints.index("RightToeBase_End")], 1]
    assert -0.05 < toes.min() < 0.05
    # Crown above neck above pelvis above knees above ankles, every frame.
    y = canonical.positions[..., 1]
    i = skeleton.INDEX
    assert (y[:, i["head"]] > y[:, i["neck"]]).all()
    assert (y[:, i["neck"]] > skeleton.pelvis(canonical.positions)[:, 1]).all()
    assert (y[:, i["left_knee"]] > y[:, i["left_ankle"]]).all()


@pytest.mark.needs_shared_data
@pytest.mark.parametrize("stem", ["20_05", "21_05", "20_07", "21_07"])
def test_walkers_move_at_walking_speed_facing_forward(cmu, stem):
    motion = cmu[stem][3]
    root = skeleton.pelvis(motion.positions)[:, [0, 2]]
    speed = np.linalg.norm(np.diff(root, axis=0), axis=-1) * motion.fps
    assert 0.9 < speed.mean() < 1.6  # m/s: checks the scale independently of body size
    step = root[-1] - root[0]
    h = heading(motion.positions)
    facing = np.stack([np.cos(h), -np.sin(h)], axis=-1)  # (x, z) on the floor
    assert np.median(facing @ (step / np.linalg.norm(step))) > 0.9  # left and right are the person's own


@pytest.mark.needs_shared_data
@pytest.mark.parametrize("first", [a for a, _ in PAIRS])
def test_the_two_files_of_a_pair_share_one_world_frame(pairs, first):
    pair = pairs[first]
    a, b = pair.a.positions, pair.b.positions
    assert pair.a.frames == pair.b.frames > 50
    assert pair.label in ("synchronized_walk", "soldiers_march")
    # Side by side: a vertical plane x = const separates them in every frame.
    assert (a[..., 0].max(axis=1) < b[..., 0].min(axis=1) - 0.1).all()
    nearest = np.linalg.norm(a[:, :, None] - b[:, None], axis=-1).min()
    assert nearest > 0.2
    # ... and they walk the same way, at the same pace.
    travel_a = skeleton.pelvis(a)[-1] - skeleton.pelvis(a)[0]
    travel_b = skeleton.pelvis(b)[-1] - skeleton.pelvis(b)[0]
    assert travel_a @ travel_b / (np.linalg.norm(travel_a) * np.linalg.norm(travel_b)) > 0.95


@pytest.mark.needs_shared_data
def test_canonical_mapping_uses_the_head_end_site_as_the_crown(cmu):
    clip, _, full, canonical = cmu["20_05"]
    for name, cmu_name in CMU_TO_CANONICAL.items():
        np.testing.assert_allclose(canonical.positions[0, skeleton.INDEX[name]], full.positions[0, full.joints.index(cmu_name)])
    assert "Head_End" in clip.hierarchy.names
    crown = full.positions[:, full.joints.index("Head_End"), 1]
    assert (crown >= full.positions[..., 1].max(axis=1) - 1e-9).mean() > 0.9  # the highest point when standing


@pytest.mark.needs_shared_data
def test_mismatched_pair_lengths_fail_unless_trimmed(shared_data):
    folder = shared_data / "cmu-mocap"
    with pytest.raises(InputError, match="frames"):
        load_bvh_pair(folder / "18_01.bvh", folder / "18_02.bvh")
    pair = load_bvh_pair(folder / "18_01.bvh", folder / "18_02.bvh", trim=True)
    assert pair.a.frames == pair.b.frames


# --- small hand-written files ----------------------------------------------------------------

def _bvh(order: str, child_offset: str, frames: list[str], extra_child_channels: str = "") -> str:
    return (
        "HIERARCHY\nROOT Root\n{\n  OFFSET 0 0 0\n"
        f"  CHANNELS 6 Xposition Yposition Zposition {order}\n"
        "  JOINT Child\n  {\n"
        f"    OFFSET {child_offset}\n"
        f"    CHANNELS {len(extra_child_channels.split())} {extra_child_channels}\n"
        "    End Site\n    {\n      OFFSET 0 2 0\n    }\n  }\n}\n"
        f"MOTION\nFrames: {len(frames)}\nFrame Time: 0.5\n" + "\n".join(frames) + "\n"
    )


def test_channel_order_is_the_order_of_rotation(tmp_path):
    # R = Rz(90) @ Rx(90) takes +x to +y; R = Rx(90) @ Rz(90) takes +x to +z.
    zx = tmp_path / "zx.bvh"
    zx.write_text(_bvh("Zrotation Xrotation Yrotation", "1 0 0", ["1 2 3 90 90 0"]))
    xz = tmp_path / "xz.bvh"
    xz.write_text(_bvh("Xrotation Zrotation Yrotation", "1 0 0", ["1 2 3 90 90 0"]))
    p_zx, p_xz = read_bvh(zx).positions()[0], read_bvh(xz).positions()[0]
    np.testing.assert_allclose(p_zx[0], [1, 2, 3])
    np.testing.assert_allclose(p_zx[1], [1, 3, 3], atol=1e-12)
    np.testing.assert_allclose(p_xz[1], [1, 2, 4], atol=1e-12)


def test_end_sites_and_position_channels_on_a_child(tmp_path):
    path = tmp_path / "e.bvh"
    path.write_text(_bvh("Zrotation Yrotation Xrotation", "1 0 0", ["0 0 0 0 0 0 0.5 0 0", "0 0 0 90 0 0 0 0 0"],
                         extra_child_channels="Xposition Yposition Zposition"))
    clip = read_bvh(path)
    assert clip.hierarchy.names == ("Root", "Child", "Child_End")
    assert clip.hierarchy.parents == (-1, 0, 1)
    assert clip.fps == 2.0
    p = clip.positions()
    np.testing.assert_allclose(p[0, 1], [1.5, 0, 0])
    np.testing.assert_allclose(p[0, 2], [1.5, 2, 0])
    np.testing.assert_allclose(p[1, 2], [-2, 1, 0], atol=1e-12)  # Rz(90): offset (1,0,0)->(0,1,0), (0,2,0)->(-2,0,0)


def test_forward_kinematics_is_vectorised_over_frames(tmp_path):
    path = tmp_path / "v.bvh"
    angles = np.linspace(-170, 170, 50)
    path.write_text(_bvh("Zrotation Yrotation Xrotation", "1 0 0", [f"0 0 0 {a} 0 0" for a in angles]))
    clip = read_bvh(path)
    p = forward_kinematics(clip.hierarchy, clip.values)
    expected = np.stack([np.cos(np.radians(angles)), np.sin(np.radians(angles)), 0 * angles], axis=-1)
    np.testing.assert_allclose(p[:, 1], expected, atol=1e-12)


def test_resample_interpolates_positions_on_a_uniform_grid():
    times = np.array([0.0, 0.1, 0.3, 0.4])
    positions = np.array([0.0, 1.0, 3.0, 4.0])[:, None, None] * np.ones((1, 2, 3))
    out = resample(positions, times, fps=20.0)
    assert out.shape == (9, 2, 3)
    np.testing.assert_allclose(out[:, 0, 0], np.arange(9) * 0.5)


def test_load_bvh_keeps_all_joints_or_maps_canonical_ones(tmp_path):
    path = tmp_path / "small.bvh"
    path.write_text(_bvh("Zrotation Yrotation Xrotation", "1 0 0", ["0 0 0 0 0 0", "0 0 0 0 0 0"]))
    motion = load_bvh(path, fps=None, joints="all", scale=1.0)
    assert motion.joints == ("Root", "Child", "Child_End") and motion.frames == 1
    with pytest.raises(InputError, match="canonical"):
        load_bvh(path)


# --- malformed files -------------------------------------------------------------------------

GOOD = _bvh("Zrotation Yrotation Xrotation", "1 0 0", ["0 0 0 0 0 0", "1 2 3 4 5 6"])


@pytest.mark.parametrize("text, problem, line", [
    (GOOD.rsplit("\n", 2)[0] + "\n", "truncated: 1 of 2 frame lines", 19),
    (GOOD.replace("1 2 3 4 5 6", "1 2 3 4 five 6"), "bad number 'five'", 20),
    (GOOD.replace("1 2 3 4 5 6", "1 2 3 4 5"), "frame 2 has 5 values, the hierarchy has 6 channels", 20),
    (GOOD.replace("CHANNELS 6 Xposition", "CHANNELS 7 Xposition"), "declares 7 channels but names 6", 5),
    (GOOD.replace("Xrotation\n", "Wrotation\n", 1), "unknown channel 'wrotation'", 5),
    (GOOD.replace("OFFSET 1 0 0", "OFFSET 1 0"), "expected OFFSET x y z", 8),
    (GOOD + "7 8 9 1 2 3\n", "more frame lines", 21),
    (GOOD.replace("Frames: 2", "Frames: two"), "expected 'Frames: N'", 17),
    (GOOD.replace("MOTION", "ROOT Other"), "second ROOT", 16),
    ("", "file ends early: expected HIERARCHY", None),
    ("x y z\n1 2 3\n", "expected HIERARCHY", 1),
    (GOOD.split("MOTION")[0], "file ends early: expected MOTION", 15),
    (GOOD.split("Frames")[0] + "Frames: 0\nFrame Time: 0.5\n", "no frames", 17),
    (GOOD.replace("      OFFSET 0 2 0", "      OFFSET 0 2 0\n      CHANNELS 1 Xrotation"), "CHANNELS in an End Site", 13),
    (GOOD.replace("  JOINT Child\n  {", "  JOINT Child\n  ("), "expected '{' after JOINT", 7),
])
def test_malformed_bvh_names_file_line_and_problem(tmp_path, text, problem, line):
    path = tmp_path / "bad.bvh"
    path.write_text(text)
    with pytest.raises(InputError) as info:
        read_bvh(path)
    assert info.value.source == str(path)
    assert problem in info.value.problem
    assert info.value.line == line
    assert str(path) in str(info.value)


def test_binary_garbage_is_not_a_bvh_file(tmp_path):
    path = tmp_path / "garbage.bvh"
    path.write_bytes(np.random.default_rng(0).integers(0, 256, 4096, dtype=np.uint8).tobytes())
    with pytest.raises(InputError, match="binary|UTF-8"):
        read_bvh(path)


def test_missing_file(tmp_path):
    with pytest.raises(InputError, match="cannot read"):
        read_bvh(tmp_path / "absent.bvh")


# ---------------------------------------------------------------------- writing

def test_written_bvh_reads_back_within_a_millimetre(tmp_path):
    take = synthesize("pull", takes=1, seed=2, frames=60)[0]
    for person in (take.a, take.b):  # rigid bones: read back exactly, to the printed precision
        path = write_bvh(tmp_path / "p.bvh", person.positions, person.fps)
        motion = load_bvh(path, fps=None, drop_reference=False, scale=WRITTEN_SCALE)
        assert motion.joints == skeleton.JOINTS and motion.fps == 30.0
        assert np.linalg.norm(motion.positions - person.positions, axis=-1).max() < 0.001
    clip = read_bvh(path)
    assert clip.hierarchy.names[0] == "Neck" and clip.values.shape == (60, 6 + 3 * 17)
    # A bone that changes length is written at its mean length: the direction is kept.
    stretched = take.b.positions.copy()
    stretched[30:, skeleton.INDEX["right_wrist"]] += 0.02 * (stretched[30:, skeleton.INDEX["right_wrist"]]
                                                            - stretched[30:, skeleton.INDEX["right_elbow"]])
    motion = load_bvh(write_bvh(tmp_path / "s.bvh", stretched, 30.0), fps=None, drop_reference=False, scale=WRITTEN_SCALE)
    error = np.linalg.norm(motion.positions - stretched, axis=-1)
    assert error.max() > 0.001 and error.max() < 0.01


def test_writing_bvh_refuses_other_bodies(tmp_path):
    with pytest.raises(InputError, match="positions"):
        write_bvh(tmp_path / "x.bvh", np.zeros((5, 8, 3)), 30.0)
    with pytest.raises(InputError, match="fps"):
        write_bvh(tmp_path / "x.bvh", np.zeros((5, 14, 3)), 0.0)
