"""``vfriend data synth | inspect | sheet`` run through ``service.cli.main``."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from pipeline import skeleton
from pipeline.mocap import hhi
from pipeline.mocap.native import load_interactions, save_interactions
from pipeline.motion import Interaction, Motion
from service.cli import main

KEYS = {"name", "label", "frames", "fps", "joints", "people", "duration_s", "bone_length_cv", "hip_height_m"}
CMU_FILES = ("18_01", "18_02", "20_05", "21_05", "20_07", "21_07")


def _inspect(capsys, *paths) -> list[dict]:
    assert main(["data", "inspect", *map(str, paths), "--json"]) == 0
    out = capsys.readouterr().out
    return json.loads(out)["clips"]  # exactly one JSON object


@pytest.mark.needs_shared_data
@pytest.mark.parametrize("stem", CMU_FILES)
def test_inspect_each_cmu_file(capsys, shared_data, stem):
    (clip,) = _inspect(capsys, shared_data / "cmu-mocap" / f"{stem}.bvh")
    assert KEYS <= set(clip)
    assert clip["name"] == stem and clip["people"] == 1 and clip["fps"] == 30.0
    assert clip["joints"] == list(skeleton.JOINTS)
    assert clip["joint_map"]["head"] == "Head_End" and clip["joint_map"]["left_wrist"] == "LeftHand"
    assert 0.8 < clip["hip_height_m"] < 1.15
    assert clip["bone_length_cv"] < 0.03  # only the spine-spanning neck-hip edges bend
    assert clip["duration_s"] == pytest.approx(clip["frames"] / 30, abs=1e-3)


@pytest.mark.needs_shared_data
def test_inspect_the_cmu_pairs(capsys, shared_data):
    folder = shared_data / "cmu-mocap"
    for a, b, label in (("20_05", "21_05", "synchronized_walk"), ("20_07", "21_07", "soldiers_march")):
        (clip,) = _inspect(capsys, folder / f"{a}.bvh", folder / f"{b}.bvh")
        assert KEYS <= set(clip)
        assert (clip["name"], clip["label"], clip["people"]) == (f"{a}+{b}", label, 2)
        assert 0.8 < clip["hip_height_m"] < 1.15


@pytest.mark.needs_shared_data
def test_inspect_the_two_person_text_data(capsys, shared_data):
    clips = _inspect(capsys, shared_data / "hhi-butepage")
    assert len(clips) == 32
    for clip in clips:
        assert set(clip) == KEYS
        assert clip["people"] == 2 and clip["joints"] == list(hhi.JOINTS)
        assert clip["hip_height_m"] is None  # upper bodies only
        assert clip["label"] in ("parachute", "rocket", "shaking", "waving")
        assert clip["frames"] > 90 and clip["bone_length_cv"] > 0  # a depth camera's skeleton is not rigid
    (one,) = [c for c in _inspect(capsys, shared_data / "hhi-butepage" / "waving") if c["name"] == "waving/pair_2_rec_1"]
    assert one["frames"] == next(c for c in clips if c["name"] == "waving/pair_2_rec_1")["frames"]


def test_inspect_a_native_file(capsys, tmp_path):
    a = skeleton.rest_pose(1.75, (-0.5, 0.0), 0.0)
    b = skeleton.rest_pose(1.75, (0.5, 0.0), np.pi)
    take = Interaction(Motion(np.repeat(a[None], 45, 0), skeleton.JOINTS, 30.0), Motion(np.repeat(b[None], 45, 0), skeleton.JOINTS, 30.0),
                       "handshake", name="still")
    save_interactions(tmp_path / "t.npz", [take])
    (clip,) = _inspect(capsys, tmp_path / "t.npz")
    assert set(clip) == KEYS
    assert clip["hip_height_m"] == pytest.approx(0.53 * 1.75)
    assert clip["bone_length_cv"] == pytest.approx(0.0, abs=1e-12)
    assert (clip["frames"], clip["duration_s"], clip["people"]) == (45, 1.5, 2)


def test_inspect_reports_bad_input_as_an_error(capsys, tmp_path):
    (tmp_path / "broken.bvh").write_text("HIERARCHY\nROOT x\n{\n")
    assert main(["data", "inspect", str(tmp_path / "broken.bvh")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and "broken.bvh" in err and "file ends early" in err


def _colour_fraction(image: np.ndarray, bgr: tuple[int, int, int]) -> float:
    return float((np.abs(image.astype(int) - np.array(bgr)).sum(axis=-1) < 30).mean())


@pytest.mark.needs_shared_data
def test_sheet_of_a_bvh_pair_is_a_png_with_both_people(capsys, shared_data, tmp_path):
    out = tmp_path / "walk.png"
    folder = shared_data / "cmu-mocap"
    assert main(["data", "sheet", str(folder / "20_05.bvh"), str(folder / "21_05.bvh"), "--out", str(out)]) == 0
    assert "wrote" in capsys.readouterr().out
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    image = cv2.imread(str(out))
    assert image is not None and image.shape[1] == 8 * 200
    assert _colour_fraction(image, (0, 140, 255)) > 0.01  # A, orange
    assert _colour_fraction(image, (230, 120, 20)) > 0.01  # B, blue
    # Eight panels, each holding both people: A on the left half of the panel's figures, B right of it.
    panel = image[24:, :200]
    a_cols = np.flatnonzero((np.abs(panel.astype(int) - [0, 140, 255]).sum(-1) < 30).any(axis=0))
    b_cols = np.flatnonzero((np.abs(panel.astype(int) - [230, 120, 20]).sum(-1) < 30).any(axis=0))
    assert a_cols.max() < b_cols.min()


@pytest.mark.needs_shared_data
def test_sheet_of_one_person_and_of_upper_bodies(capsys, shared_data, tmp_path):
    assert main(["data", "sheet", str(shared_data / "cmu-mocap" / "18_01.bvh"), "--out", str(tmp_path / "one.png")]) == 0
    one = cv2.imread(str(tmp_path / "one.png"))
    assert _colour_fraction(one, (0, 140, 255)) > 0.01 and _colour_fraction(one, (230, 120, 20)) == 0
    assert main(["data", "sheet", str(shared_data / "hhi-butepage" / "shaking"), "--out", str(tmp_path / "hhi.png")]) == 0
    sheet = cv2.imread(str(tmp_path / "hhi.png"))
    assert sheet.shape[0] == 8 * (24 + 260)  # one titled row per recording
    capsys.readouterr()


def test_sheet_needs_a_png_name(tmp_path, capsys):
    assert main(["data", "sheet", "synth:handshake", "--out", str(tmp_path / "x.jpg")]) == 2
    assert "PNG" in capsys.readouterr().err


def test_synth_command_writes_a_native_file(tmp_path, capsys):
    pytest.importorskip("pipeline.mocap.synth", reason="needs the synthesiser (pipeline/mocap/synth.py)")
    out = tmp_path / "hs.npz"
    assert main(["data", "synth", "--action", "handshake", "--takes", "2", "--seed", "3", "--frames", "40", "--out", str(out)]) == 0
    line = capsys.readouterr().out.strip()
    assert "\n" not in line and "2 handshake takes" in line
    takes = load_interactions(out)
    assert len(takes) == 2 and all(t.frames == 40 and t.label == "handshake" for t in takes)
