import subprocess
import sys

import pytest

from service.cli import build_parser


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
