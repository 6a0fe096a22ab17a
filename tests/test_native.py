"""Native interaction files: round trip and every way a file can be bad."""

from __future__ import annotations

import json
import zipfile

import numpy as np
import pytest

from pipeline import skeleton
from pipeline.errors import InputError
from pipeline.mocap.native import FORMAT, VERSION, load_interactions, save_interactions
from pipeline.motion import Interaction, Motion


def _takes(n: int = 3) -> list[Interaction]:
    rng = np.random.default_rng(1)
    takes = []
    for i in range(n):
        frames = 20 + 5 * i
        a = skeleton.rest_pose(1.7, (-0.5, 0.0), 0.0)[None] + rng.normal(0, 0.01, (frames, 14, 3))
        b = skeleton.rest_pose(1.8, (0.5, 0.0), np.pi)[None] + rng.normal(0, 0.01, (frames, 14, 3))
        takes.append(Interaction(Motion(a, skeleton.JOINTS, 30.0, f"a{i}"), Motion(b, skeleton.JOINTS, 30.0, f"b{i}"),
                                 "handshake", name=f"take_{i}", meta={"seed": i, "pair": [1, 2], "note": "ünïcode"}))
    return takes


def test_round_trip_keeps_arrays_labels_names_and_meta(tmp_path):
    path = tmp_path / "takes.npz"
    takes = _takes()
    save_interactions(path, takes)
    loaded = load_interactions(path)
    assert len(loaded) == len(takes)
    for got, want in zip(loaded, takes):
        np.testing.assert_array_equal(got.a.positions, want.a.positions)
        np.testing.assert_array_equal(got.b.positions, want.b.positions)
        assert (got.label, got.name, got.meta, got.fps, got.joints) == (want.label, want.name, want.meta, want.fps, want.joints)
        assert (got.a.name, got.b.name) == (want.a.name, want.b.name)


def test_the_file_is_plain_arrays_plus_a_json_string(tmp_path):
    path = tmp_path / "takes.npz"
    save_interactions(path, _takes(2))
    with np.load(path, allow_pickle=False) as archive:
        assert sorted(archive.files) == ["a_0", "a_1", "b_0", "b_1", "metadata"]
        metadata = json.loads(str(archive["metadata"]))
    assert metadata["format"] == FORMAT and metadata["version"] == VERSION
    assert metadata["joints"] == list(skeleton.JOINTS) and metadata["fps"] == 30.0
    assert [t["label"] for t in metadata["takes"]] == ["handshake", "handshake"]


def test_other_joint_sets_round_trip(tmp_path):
    joints = ("head", "torso", "left_wrist")
    a = Motion(np.ones((5, 3, 3)), joints, 25.0, "u1")
    take = Interaction(a, Motion(np.zeros((5, 3, 3)), joints, 25.0, "u2"), "waving", name="w")
    save_interactions(tmp_path / "w.npz", [take])
    (loaded,) = load_interactions(tmp_path / "w.npz")
    assert loaded.joints == joints and loaded.fps == 25.0


def _rewrite(path, **changes):
    """Re-save ``path`` with metadata fields replaced (or arrays removed where the value is None)."""
    with np.load(path, allow_pickle=False) as archive:
        arrays = {k: archive[k] for k in archive.files}
    metadata = json.loads(str(arrays["metadata"]))
    for key, value in changes.items():
        if key in arrays and value is None:
            del arrays[key]
        else:
            metadata[key] = value
    arrays["metadata"] = np.array(json.dumps(metadata))
    np.savez(path, **arrays)


@pytest.mark.parametrize("damage, problem", [
    (lambda p: _rewrite(p, version=VERSION + 1), "newer version"),
    (lambda p: _rewrite(p, format="something-else"), "not a vfriend-interactions file"),
    (lambda p: _rewrite(p, a_1=None), "missing array 'a_1'"),
    (lambda p: _rewrite(p, joints=["head"]), "expected (T, 1, 3)"),
    (lambda p: _rewrite(p, takes="many"), "'takes' missing or of the wrong type"),
    (lambda p: p.write_bytes(p.read_bytes()[: len(p.read_bytes()) // 2]), "not a readable .npz"),
    (lambda p: p.write_bytes(np.random.default_rng(0).integers(0, 256, 2000, dtype=np.uint8).tobytes()), "not a readable .npz"),
    (lambda p: p.write_text("hello, I am text\n"), "not a readable .npz"),
    (lambda p: p.write_bytes(b""), "not a readable .npz"),
    (lambda p: np.savez(p, metadata=np.array("{not json")), "not valid JSON"),
    (lambda p: np.savez(p, other=np.zeros(3)), "no 'metadata' entry"),
    (lambda p: np.savez(p, metadata=np.array([{"a": 1}], dtype=object)), "not a readable .npz|corrupt"),
])
def test_bad_files_fail_with_input_error(tmp_path, damage, problem):
    path = tmp_path / "takes.npz"
    save_interactions(path, _takes(2))
    damage(path)
    with pytest.raises(InputError) as info:
        load_interactions(path)
    assert info.value.source == str(path)
    assert any(p in info.value.problem for p in problem.split("|")), info.value.problem


def test_a_corrupted_member_fails_with_input_error(tmp_path):
    path = tmp_path / "takes.npz"
    save_interactions(path, _takes(1))
    with zipfile.ZipFile(path) as z:
        members = {name: z.read(name) for name in z.namelist()}
    members["a_0.npy"] = members["a_0.npy"][:100]  # header intact, data cut
    with zipfile.ZipFile(path, "w") as z:
        for name, data in members.items():
            z.writestr(name, data)
    with pytest.raises(InputError, match="corrupt or truncated"):
        load_interactions(path)


def test_save_refuses_what_it_cannot_write(tmp_path):
    with pytest.raises(InputError, match="no interactions"):
        save_interactions(tmp_path / "x.npz", [])
    takes = _takes(1)
    other = Interaction(Motion(np.zeros((3, 2, 3)), ("head", "torso"), 30.0), Motion(np.zeros((3, 2, 3)), ("head", "torso"), 30.0), "x")
    with pytest.raises(InputError, match="different joint set"):
        save_interactions(tmp_path / "x.npz", takes + [other])
    takes[0].meta["bad"] = object()
    with pytest.raises(InputError, match="not JSON-serialisable"):
        save_interactions(tmp_path / "x.npz", takes)
    with pytest.raises(InputError, match="does not exist"):
        save_interactions(tmp_path / "no" / "x.npz", _takes(1))
    with pytest.raises(InputError, match="no such file"):
        load_interactions(tmp_path / "absent.npz")
