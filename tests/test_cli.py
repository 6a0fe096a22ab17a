import subprocess
import sys

import numpy as np
import pytest

from pipeline.mocap.synth import synthesize
from pipeline.models.bundle import train_model
from pipeline.vision.video import VideoWriter
from service.cli import build_parser, main


def test_help_lists_every_command():
    text = build_parser().format_help()
    for command in ("data", "train", "generate", "render-actor", "track", "eval", "run", "demo", "serve"):
        assert command in text


def test_bad_arguments_exit_with_usage():
    with pytest.raises(SystemExit) as exc:
        build_parser().parse_args(["render-actor", "--motion", "x.bvh", "--size", "huge", "--out", "d"])
    assert exc.value.code == 2


def test_console_script_runs():
    out = subprocess.run([sys.executable, "-m", "service.cli", "--help"], capture_output=True, text=True, check=True)
    assert "vfriend" in out.stdout


def test_demo_and_run_take_the_tracker_seed():
    parser = build_parser()
    assert parser.parse_args(["demo"]).seed == 0 and parser.parse_args(["demo", "--seed", "2"]).seed == 2
    assert parser.parse_args(["run", "v.mp4", "--model", "m.npz", "--out", "o", "--seed", "1"]).seed == 1


@pytest.fixture(scope="module")
def small_job(tmp_path_factory):
    """A model bundle and a 4-frame video to give `vfriend run`."""
    folder = tmp_path_factory.mktemp("run")
    train_model(synthesize("handshake", takes=2, seed=0, frames=40), n_states=3, seed=0).save(folder / "model.npz")
    with VideoWriter(folder / "clip.mp4", 10.0, (64, 48)) as writer:
        for _ in range(4):
            writer.write(np.full((48, 64, 3), 128, np.uint8))
    return folder / "model.npz", folder / "clip.mp4"


def test_run_refuses_an_output_it_cannot_write_naming_it(small_job, tmp_path, capsys):
    model, clip = small_job
    a_file = tmp_path / "taken"
    a_file.write_text("")
    assert main(["run", str(clip), "--model", str(model), "--out", str(a_file)]) == 2
    assert "--out" in capsys.readouterr().err and a_file.read_text() == ""
    assert main(["run", str(clip), "--model", str(model), "--out", str(a_file / "below")]) == 2
    assert "cannot be created" in capsys.readouterr().err


def test_a_text_file_as_model_is_not_a_zip_archive(small_job, tmp_path, capsys):
    _, clip = small_job
    text = tmp_path / "notes.npz"
    text.write_text("not a model")
    assert main(["run", str(clip), "--model", str(text), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert "not a zip archive" in err and "allow_pickle" not in err and "pickle.load" not in err


def test_a_run_that_fails_leaves_no_empty_folder(small_job, tmp_path, capsys):
    model, clip = small_job
    broken = tmp_path / "camera.json"
    broken.write_text("{")
    out = tmp_path / "new" / "out"
    assert main(["run", str(clip), "--model", str(model), "--camera", str(broken), "--out", str(out)]) == 2
    assert "camera.json" in capsys.readouterr().err and not (tmp_path / "new").exists()
