"""``vfriend train``, ``vfriend generate`` and ``vfriend eval generation`` through service.cli.main."""

from __future__ import annotations

import json

import numpy as np
import pytest
from cli_helpers import json_line

from pipeline.mocap.bvh import WRITTEN_SCALE, load_bvh
from pipeline.mocap.native import load_interactions, save_interactions
from pipeline.mocap.synth import synthesize
from pipeline.models.bundle import ModelBundle
from service.cli import main


@pytest.fixture(scope="module")
def takes_file(tmp_path_factory):
    path = tmp_path_factory.mktemp("data") / "handshake.npz"
    save_interactions(path, synthesize("handshake", takes=3, seed=0, frames=60))
    return path


@pytest.fixture(scope="module")
def model_file(takes_file, tmp_path_factory):
    path = tmp_path_factory.mktemp("model") / "handshake-model.npz"
    assert main(["train", "--data", str(takes_file), "--states", "4", "--out", str(path)]) == 0
    return path


def test_train_prints_a_summary(takes_file, tmp_path, capsys):
    out = tmp_path / "m.npz"
    assert main(["train", "--data", str(takes_file), "--states", "3", "--seed", "2", "--out", str(out)]) == 0
    summary = json_line(capsys)
    assert summary["action"] == "handshake" and summary["frames"] == 180 and summary["takes"] == 3
    assert summary["states"] == 3 and set(summary["components"]) == {"a", "b"} and summary["seconds"] >= 0
    bundle = ModelBundle.load(out)
    assert bundle.n_states == 3 and bundle.info["seed"] == 2 and str(takes_file) in bundle.info["source"]


def test_train_on_synthesised_data(tmp_path, capsys):
    out = tmp_path / "push.npz"
    assert main(["train", "--data", "synth:push", "--states", "3", "--out", str(out)]) == 0
    summary = json_line(capsys)
    assert summary["action"] == "push" and summary["takes"] == 4


def test_train_needs_one_action(tmp_path, capsys):
    assert main(["train", "--data", "synth:all", "--states", "3", "--out", str(tmp_path / "m.npz")]) == 2
    assert "--action" in capsys.readouterr().err
    assert main(["train", "--data", "synth:all", "--action", "pull", "--states", "3",
                 "--out", str(tmp_path / "m.npz")]) == 0
    assert json_line(capsys)["action"] == "pull"


def test_train_reports_bad_data(tmp_path, capsys):
    assert main(["train", "--data", "synth:dance", "--out", str(tmp_path / "m.npz")]) == 2
    assert "synth:dance" in capsys.readouterr().err
    assert main(["train", "--data", str(tmp_path / "absent.npz"), "--out", str(tmp_path / "m.npz")]) == 2
    assert "absent.npz" in capsys.readouterr().err


def test_generate_writes_a_and_the_friend(model_file, tmp_path, capsys):
    source = tmp_path / "input.npz"
    inputs = synthesize("handshake", takes=2, seed=5, frames=40)
    save_interactions(source, inputs)
    out = tmp_path / "friend.npz"
    assert main(["generate", "--model", str(model_file), "--input", str(source), "--out", str(out)]) == 0
    assert json_line(capsys)["takes"] == 2
    written = load_interactions(out)
    bundle = ModelBundle.load(model_file)
    for take, given in zip(written, inputs):
        np.testing.assert_allclose(take.a.positions, given.a.positions)
        np.testing.assert_allclose(take.b.positions, bundle.generate(given.a.positions))
        assert take.label == "handshake" and take.meta["method"] == "viterbi"


def test_generate_online_and_paper(model_file, tmp_path, capsys):
    source = tmp_path / "input.npz"
    given = synthesize("handshake", takes=1, seed=6, frames=40)
    save_interactions(source, given)
    bundle = ModelBundle.load(model_file)
    for extra, kwargs in ((["--lag", "10"], {"lag": 10}), (["--method", "paper"], {"method": "paper"})):
        out = tmp_path / "friend.npz"
        assert main(["generate", "--model", str(model_file), "--input", str(source), "--out", str(out), *extra]) == 0
        capsys.readouterr()
        np.testing.assert_allclose(load_interactions(out)[0].b.positions, bundle.generate(given[0].a.positions, **kwargs))
    assert main(["generate", "--model", str(model_file), "--input", str(source), "--out", str(out),
                 "--method", "paper", "--lag", "5"]) == 2
    assert "--lag" in capsys.readouterr().err


def test_generate_takes_the_models_action_from_mixed_input(model_file, tmp_path, capsys):
    source = tmp_path / "mixed.npz"
    save_interactions(source, synthesize("handshake", takes=2, seed=5, frames=40)
                      + synthesize("push", takes=1, seed=5, frames=40))
    out = tmp_path / "friend.npz"
    assert main(["generate", "--model", str(model_file), "--input", str(source), "--out", str(out)]) == 0
    assert json_line(capsys)["takes"] == 2  # the handshakes only: the model is a handshake's
    assert main(["generate", "--model", str(model_file), "--input", str(source), "--action", "push",
                 "--out", str(out)]) == 0  # asked for: the handshake model over a push
    assert json_line(capsys)["takes"] == 1
    assert main(["generate", "--model", str(model_file), "--input", str(source), "--action", "pull",
                 "--out", str(out)]) == 2
    assert "no action 'pull'" in capsys.readouterr().err
    others = tmp_path / "others.npz"
    save_interactions(others, synthesize("push", takes=1, seed=5, frames=40) + synthesize("pull", takes=1, seed=5, frames=40))
    assert main(["generate", "--model", str(model_file), "--input", str(others), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "others.npz" in err and "'handshake'" in err and "--action" in err


def test_generate_reports_a_bad_model(takes_file, tmp_path, capsys):
    bad = tmp_path / "bad.npz"
    bad.write_bytes(b"\x00" * 100)
    assert main(["generate", "--model", str(bad), "--input", str(takes_file), "--out", str(tmp_path / "o.npz")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error:") and "bad.npz" in err
    # an interaction file is not a model
    assert main(["generate", "--model", str(takes_file), "--input", str(takes_file), "--out", str(tmp_path / "o.npz")]) == 2
    assert "model bundle" in capsys.readouterr().err


def test_eval_generation_on_synthesised_data(capsys):
    assert main(["eval", "generation", "--data", "synth:pull", "--states", "3", "--json"]) == 0
    result = json_line(capsys)
    assert set(result) >= {"actions", "overall", "parameters"}
    assert set(result["actions"]) == {"pull"}
    overall = result["overall"]
    assert overall["takes"] == 4 and set(overall["methods"]) == {
        "trellis_viterbi", "trellis_paper", "online_viterbi", "nearest_neighbour", "state_mean", "mean_pose"}
    assert overall["real"]["recognised"] is None  # one action: nothing to tell it from
    assert result["parameters"]["test"] == ["synth:pull"]


def test_eval_generation_test_file(takes_file, tmp_path, capsys):
    test = tmp_path / "test.npz"
    save_interactions(test, synthesize("handshake", takes=1, seed=3, frames=60))
    assert main(["eval", "generation", "--data", str(takes_file), "--test", str(test), "--states", "3"]) == 0
    assert json_line(capsys)["overall"]["takes"] == 1


def test_eval_generation_argument_errors(takes_file, capsys):
    assert main(["eval", "generation", "--data", str(takes_file)]) == 2
    assert "--test" in capsys.readouterr().err
    assert main(["eval", "generation", "--data", "synth:push", "--test-pairs", "4"]) == 2
    assert "pairs" in capsys.readouterr().err
    assert main(["eval", "generation", "--data", str(takes_file), "--test", str(takes_file),
                 "--folds", "leave-one-pair-out"]) == 2
    assert "--folds" in capsys.readouterr().err
    # The training file named again as the test data: refused, not scored on what it trained on.
    assert main(["eval", "generation", "--data", str(takes_file), "--test", str(takes_file)]) == 2
    assert "is the training data itself" in capsys.readouterr().err


@pytest.mark.slow
def test_eval_generation_folds_on_synthesised_data(capsys):
    assert main(["eval", "generation", "--data", "synth:handshake", "synth:push", "--folds", "leave-one-pair-out",
                 "--states", "4", "--json"]) == 0
    result = json_line(capsys)
    assert len(result["folds"]) == 4 and result["overall"]["takes"] == 8
    assert all(fold["takes"] == 2 for fold in result["folds"])  # a handshake and a push held out each time
    # What generation promises, over the held-out takes (measured: real partners recognised 0.875;
    # the trellis 128 mm and recognised 1.0, against 157-162 mm for the baselines).
    overall, methods = result["overall"], result["overall"]["methods"]
    viterbi = methods["trellis_viterbi"]
    assert overall["real"]["recognised"] >= 0.75
    assert viterbi["recognised"] >= overall["real"]["recognised"]
    assert viterbi["mpjpe_mm"] < 190
    for baseline in ("nearest_neighbour", "state_mean", "mean_pose"):
        assert viterbi["mpjpe_mm"] < methods[baseline]["mpjpe_mm"]


@pytest.mark.slow
@pytest.mark.needs_shared_data
def test_eval_generation_held_out_pair(shared_data, capsys):
    folder = str(shared_data / "hhi-butepage")
    args = ["eval", "generation", "--data", folder, "--train-pairs", "1,2,3", "--test-pairs", "4", "--states", "20", "--json"]
    assert main(args) == 0
    result = json_line(capsys)
    assert set(result["actions"]) == {"shaking", "waving", "rocket", "parachute"}
    assert result["overall"]["takes"] == 8
    assert main(["eval", "generation", "--data", folder, "--train-pairs", "1,2,4", "--test-pairs", "4"]) == 2
    assert "also training pairs" in capsys.readouterr().err


def test_generate_writes_the_friend_and_the_person_as_bvh(model_file, tmp_path, capsys):
    take = tmp_path / "take.npz"
    assert main(["data", "synth", "--action", "handshake", "--takes", "1", "--seed", "7", "--out", str(take)]) == 0
    capsys.readouterr()
    out = tmp_path / "friend.bvh"
    assert main(["generate", "--model", str(model_file), "--input", str(take), "--out", str(out), "--bvh-person"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["files"] == [str(out), str(tmp_path / "friend.person.bvh")]
    generated = main(["generate", "--model", str(model_file), "--input", str(take), "--out", str(tmp_path / "f.npz")])
    assert generated == 0
    friend = load_interactions(tmp_path / "f.npz")[0].b.positions
    read = load_bvh(out, fps=None, drop_reference=False, scale=WRITTEN_SCALE).positions
    assert read.shape == friend.shape
    assert load_bvh(tmp_path / "friend.person.bvh", fps=None, drop_reference=False, scale=WRITTEN_SCALE).frames == len(friend)
