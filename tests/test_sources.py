"""Data sources: dispatch on what a path is, selection by action and pair, clear errors."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline import skeleton
from pipeline.errors import InputError
from pipeline.mocap.native import save_interactions
from pipeline.mocap.sources import load_clips, load_interactions_from
from pipeline.motion import Interaction, Motion


@pytest.fixture(scope="module")
def cmu(shared_data):
    return shared_data / "cmu-mocap"


@pytest.fixture(scope="module")
def hhi_root(shared_data):
    return shared_data / "hhi-butepage"


def _native(tmp_path, labels=("handshake", "push")):
    takes = []
    for i, label in enumerate(labels):
        a = np.repeat(skeleton.rest_pose(1.7, (-0.5, 0.0), 0.0)[None], 10, axis=0)
        b = np.repeat(skeleton.rest_pose(1.7, (0.5, 0.0), np.pi)[None], 10, axis=0)
        takes.append(Interaction(Motion(a, skeleton.JOINTS, 30.0), Motion(b, skeleton.JOINTS, 30.0), label, name=f"t{i}"))
    path = tmp_path / "takes.npz"
    save_interactions(path, takes)
    return path


@pytest.mark.needs_shared_data
def test_a_bvh_pair_is_one_interaction(cmu):
    (take,) = load_interactions_from([str(cmu / "20_05.bvh"), str(cmu / "21_05.bvh")])
    assert take.name == "20_05+21_05" and take.joints == skeleton.JOINTS and take.fps == 30.0
    (slow,) = load_interactions_from([str(cmu / "20_05.bvh"), str(cmu / "21_05.bvh")], fps=60.0)
    assert slow.fps == 60.0 and slow.frames == 2 * take.frames - 1


@pytest.mark.needs_shared_data
def test_a_single_bvh_is_a_clip_but_not_an_interaction(cmu):
    (motion,) = load_clips([str(cmu / "18_01.bvh")])
    assert isinstance(motion, Motion) and motion.name == "18_01" and motion.joints == skeleton.JOINTS
    with pytest.raises(InputError, match="needs two files"):
        load_interactions_from([str(cmu / "18_01.bvh")])


@pytest.mark.needs_shared_data
def test_a_two_person_text_folder_with_action_and_pairs(hhi_root):
    takes = load_interactions_from([str(hhi_root)], action="waving", pairs=[1, 4])
    assert [t.name for t in takes] == ["waving/pair_1_rec_0", "waving/pair_1_rec_1", "waving/pair_4_rec_0", "waving/pair_4_rec_1"]
    assert len(load_interactions_from([str(hhi_root / "rocket")])) == 8
    with pytest.raises(InputError, match="no action 'handshake'; present: parachute, rocket, shaking, waving"):
        load_interactions_from([str(hhi_root)], action="handshake")
    with pytest.raises(InputError, match=r"pairs \[5\] not present"):
        load_interactions_from([str(hhi_root / "rocket")], pairs=[5])


def test_a_native_file_with_action_selection(tmp_path):
    path = _native(tmp_path)
    assert [t.label for t in load_interactions_from([str(path)])] == ["handshake", "push"]
    assert [t.name for t in load_interactions_from([str(path)], action="push")] == ["t1"]
    with pytest.raises(InputError, match="no action 'pull'; present: handshake, push"):
        load_interactions_from([str(path)], action="pull")
    with pytest.raises(InputError, match="no pair numbers"):
        load_interactions_from([str(path)], pairs=[1])
    assert len(load_interactions_from([str(path), str(path)])) == 4  # sources add up


def test_synth_source():
    pytest.importorskip("pipeline.mocap.synth", reason="needs the synthesiser (pipeline/mocap/synth.py)")
    takes = load_interactions_from(["synth:handshake"])
    assert len(takes) == 4 and all(t.label == "handshake" and t.joints == skeleton.JOINTS for t in takes)
    with pytest.raises(InputError):
        load_interactions_from(["synth:handshake"], action="push")


def test_unknown_paths_and_formats(tmp_path):
    with pytest.raises(InputError, match="no such file or folder"):
        load_interactions_from([str(tmp_path / "absent.npz")])
    with pytest.raises(InputError, match="no such BVH file"):
        load_interactions_from([str(tmp_path / "a.bvh"), str(tmp_path / "b.bvh")])
    (tmp_path / "notes.txt").write_text("hello")
    with pytest.raises(InputError, match="unknown data format '.txt'"):
        load_interactions_from([str(tmp_path / "notes.txt")])
    (tmp_path / "empty").mkdir()
    with pytest.raises(InputError, match="not in the two-person text format"):
        load_interactions_from([str(tmp_path / "empty")])
    with pytest.raises(InputError, match="expected synth:ACTION"):
        load_interactions_from(["synth:"])
    with pytest.raises(InputError, match="no data source"):
        load_interactions_from([])
