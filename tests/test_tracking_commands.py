"""``vfriend track``, ``vfriend eval tracking`` and ``vfriend calibrate`` through service.cli.main,
and the harness behind them (pipeline/stream/offline.py, pipeline/evaluation/tracking.py)."""

from __future__ import annotations

import json
import math

import cv2
import numpy as np
import pytest
from cli_helpers import json_line

from pipeline import body_frame, skeleton
from pipeline.errors import InputError
from pipeline.evaluation.tracking import choose_motion, evaluate_tracking, render_for_tracking, tracking_errors
from pipeline.mocap.native import save_interactions
from pipeline.mocap.synth import synthesize
from pipeline.models.bundle import ModelBundle, train_model
from pipeline.motion import Interaction, Motion
from pipeline.stream.offline import TrackedSequence, smooth_track, tracking_sheet
from pipeline.vision.calibrate import camera_from
from pipeline.vision.camera import Camera
from pipeline.vision.render import render_frames
from pipeline.vision.scene import apply_sensor_effects, procedural_room
from pipeline.vision.video import VideoWriter
from service.cli import main

#: Not 160x120: there the default camera sees a person 48 px tall, whose 2-3 px legs the
#: likelihood's 3x3 opening (body_model.Observation) erases, and the root lands 0.8 m too far.
SIZE = (320, 240)
FRAMES = 24  # frames with the person in them
EMPTY = 4  # empty frames before them
FAST = ["--layers", "2", "--particles", "32"]


@pytest.fixture(scope="module")
def model_file(tmp_path_factory):
    path = tmp_path_factory.mktemp("model") / "handshake.npz"
    assert main(["train", "--data", "synth:handshake", "--states", "6", "--out", str(path)]) == 0
    return path


@pytest.fixture(scope="module")
def clip(tmp_path_factory):
    """A held-out synthesised take of person A rendered at 320x240 through the default camera:
    ``video.mp4`` (4 empty frames, then 24 with the person), ``empty.mp4`` (the empty room),
    ``camera.json``, ``take.npz`` (the take as a native interaction file) and the truth."""
    folder = tmp_path_factory.mktemp("clip")
    test = synthesize("handshake", takes=1, seed=1000)[0]
    short = Interaction(test.a.slice(0, FRAMES), test.b.slice(0, FRAMES), test.label, "short")
    save_interactions(folder / "take.npz", [short])
    take = render_for_tracking(short.a, SIZE, seed=3)
    with VideoWriter(folder / "video.mp4", take.fps, SIZE) as video:
        for frame in [*take.background_frames[:EMPTY], *take.frames]:
            video.write(frame)
    with VideoWriter(folder / "empty.mp4", take.fps, SIZE) as video:
        for frame in take.background_frames:
            video.write(frame)
    take.camera.save(folder / "camera.json")
    return folder, take


def test_track_writes_poses(model_file, clip, tmp_path, capsys):
    folder, take = clip
    out = tmp_path / "poses.npz"
    assert main(["track", str(folder / "video.mp4"), "--model", str(model_file), "--camera", str(folder / "camera.json"),
                 "--background-clip", str(folder / "empty.mp4"), *FAST, "--out", str(out)]) == 0
    summary = json_line(capsys)
    assert summary["frames"] == EMPTY + FRAMES and summary["tracked_frames"] == FRAMES
    assert summary["fps"] == 30.0 and 0.0 < summary["mean_confidence"] <= 1.0 and summary["out"] == str(out)
    facing = summary["facing"]  # the rendered person A of a handshake faces across the view
    assert facing["frames"] == FRAMES and facing["away"] + facing["camera"] + facing["sideways"] == pytest.approx(1.0)

    with np.load(out, allow_pickle=False) as npz:
        arrays = {key: npz[key] for key in npz.files}
    n = EMPTY + FRAMES
    assert arrays["poses"].shape == (n, 14, 3) and arrays["roots"].shape == (n, 2)
    assert arrays["headings"].shape == arrays["confidences"].shape == arrays["states"].shape == (n,)
    assert arrays["states"].dtype == np.int64 and tuple(arrays["joints"]) == skeleton.JOINTS
    assert float(arrays["fps"]) == 30.0
    # Nobody in the empty frames: NaN poses, state -1, confidence 0.
    assert np.isnan(arrays["poses"][:EMPTY]).all() and np.isnan(arrays["roots"][:EMPTY]).all()
    assert (arrays["states"][:EMPTY] == -1).all() and (arrays["confidences"][:EMPTY] == 0).all()
    assert np.isfinite(arrays["poses"][EMPTY:]).all() and (arrays["states"][EMPTY:] >= 0).all()
    camera = Camera.from_dict(json.loads(str(arrays["camera"])))
    assert (camera.width, camera.height) == SIZE and np.allclose(camera.rotation, take.camera.rotation)
    # Even a 2 x 32 tracker keeps to the person. Measured: 41 mm per joint, the root 35 mm (tracker
    # seeds 0-7: 41-69 and 35-61 mm); the bounds are those of test_eval_tracking_json below.
    errors = tracking_errors(arrays["poses"][EMPTY:], take.poses)
    assert errors["mpjpe_mm"] < 150 and errors["root_error_mm"] < 130

    loaded = TrackedSequence.load(out)
    assert loaded.frames == n and loaded.tracked.sum() == FRAMES and loaded.seconds > 0


def test_track_is_reproducible_by_seed(model_file, clip, tmp_path, capsys):
    folder, _ = clip
    runs = []
    for name, seed in (("a", "1"), ("b", "1"), ("c", "2")):
        out = tmp_path / f"{name}.npz"
        assert main(["track", str(folder / "video.mp4"), "--model", str(model_file), "--background-clip",
                     str(folder / "empty.mp4"), *FAST, "--seed", seed, "--max-frames", "8", "--out", str(out)]) == 0
        runs.append(TrackedSequence.load(out).poses)
    capsys.readouterr()
    assert runs[0].shape == (8, 14, 3)
    assert np.array_equal(runs[0], runs[1], equal_nan=True) and not np.array_equal(runs[0], runs[2], equal_nan=True)


def test_track_size_estimate_and_smoothing_options(model_file, clip, tmp_path, capsys):
    folder, _ = clip
    common = ["track", str(folder / "video.mp4"), "--model", str(model_file), "--background-clip",
              str(folder / "empty.mp4"), *FAST, "--seed", "3", "--max-frames", "16"]
    plain, smoothed = tmp_path / "plain.npz", tmp_path / "smoothed.npz"
    assert main([*common, "--out", str(plain)]) == 0
    assert json_line(capsys)["smooth_frames"] == 0
    assert main([*common, "--smooth", "3", "--out", str(smoothed)]) == 0
    summary = json_line(capsys)
    assert summary["smooth_frames"] == 3 and summary["estimate_size"] is False
    raw, smooth = TrackedSequence.load(plain), TrackedSequence.load(smoothed)
    ok = raw.tracked
    # The same tracker run, its root and heading re-fitted; the body-frame poses kept.
    assert np.array_equal(ok, smooth.tracked) and not np.allclose(raw.roots[ok], smooth.roots[ok])
    assert np.allclose(body_frame.to_body_frame(raw.poses[ok])[0], body_frame.to_body_frame(smooth.poses[ok])[0], atol=1e-9)
    assert np.allclose(smooth_track(raw, 3).poses[ok], smooth.poses[ok])
    sized = tmp_path / "sized.npz"
    assert main([*common, "--estimate-size", "--out", str(sized)]) == 0
    assert json_line(capsys)["estimate_size"] is True
    assert not np.allclose(TrackedSequence.load(sized).poses[ok], raw.poses[ok])  # another tracker


def test_eval_tracking_options(model_file, clip, capsys):
    folder, _ = clip
    common = ["eval", "tracking", "--model", str(model_file), "--motion", str(folder / "take.npz"), *FAST, "--json"]
    assert main([*common, "--estimate-size", "--smooth", "4", "--smooth-lead", "1"]) == 0
    result = json_line(capsys)
    assert result["mode"] == "fixed-lag-smoothed" and result["smooth_frames"] == 4 and result["smooth_lead"] == 1
    assert 0.85 <= result["scale"] <= 1.2 and result["scale"] != 1.0
    assert main([*common, "--smooth", "2", "--smooth-lead", "3"]) == 2
    assert "--smooth-lead" in capsys.readouterr().err


def test_eval_tracking_json(model_file, clip, capsys):
    folder, _ = clip
    assert main(["eval", "tracking", "--model", str(model_file), "--motion", str(folder / "take.npz"),
                 "--size", "320x240", *FAST, "--json"]) == 0
    result = json_line(capsys)
    assert {"frames", "mpjpe_mm", "root_error_mm", "pck_150mm", "fps", "layers", "particles"} <= set(result)
    assert result["frames"] == FRAMES and result["tracked_frames"] == FRAMES
    assert result["layers"] == 2 and result["particles"] == 32 and result["size"] == "320x240"
    assert result["person"] == "A" and result["fps"] > 0
    # Measured: 59 mm, root 50 mm, PCK 0.94 (seeds 0-7: 51-104 mm, 38-97 mm, 0.80-1.00); 1.5x the worst seed.
    assert 0 < result["mpjpe_mm"] < 150 and 0 < result["root_error_mm"] < 130 and 0.55 < result["pck_150mm"] <= 1
    assert result["silhouette_f1"] > 0.9  # the background subtraction found the rendered person


def test_tracking_errors_measure_what_they_say():
    truth = np.repeat(skeleton.rest_pose(1.7)[None], 4, axis=0)
    tracked = truth + [0.0, 0.1, 0.0]  # 10 cm too high: pelvis floor position exact
    tracked[1] += [0.3, 0.0, 0.4]  # one frame 50 cm off on the floor
    tracked[3] = np.nan  # no one tracked there
    errors = tracking_errors(tracked, truth)
    assert errors["tracked_frames"] == 3
    assert errors["root_error_mm"] == pytest.approx(500 / 3)
    assert errors["mpjpe_mm"] == pytest.approx((100 + 100 + np.hypot(500, 100)) / 3)
    assert errors["pck_150mm"] == pytest.approx(2 / 3)
    assert np.isnan(tracking_errors(np.full_like(truth, np.nan), truth)["mpjpe_mm"])


def test_smoothing_straightens_a_jittered_walk_and_keeps_the_poses():
    n = 40
    t = np.arange(n)
    true_root = np.stack([0.03 * t - 0.6, 0.01 * t], axis=1)  # walking at 0.9 m/s along x
    jitter = np.where(t % 2 == 0, 0.08, -0.08)[:, None] * [0.0, 1.0]  # 8 cm along z, every other frame
    local = np.repeat(skeleton.rest_pose(1.7)[None], n, axis=0)
    local[:, skeleton.INDEX["left_wrist"], 0] += 0.01 * t  # a body-frame motion that must survive
    heading = 0.2 + 0.15 * np.where(t % 3 == 0, 1.0, -0.5)
    poses = body_frame.from_body_frame(local, true_root + jitter, heading)
    poses[20:23] = np.nan  # nobody tracked there: two runs, smoothed apart
    tracked = TrackedSequence(poses, (true_root + jitter), heading, np.zeros(n, np.int64), np.ones(n), 30.0,
                              Camera.default(320, 240))
    smooth = smooth_track(tracked, 5)
    ok = tracked.tracked
    assert np.isnan(smooth.poses[20:23]).all() and smooth.tracked.sum() == ok.sum()
    before = np.linalg.norm(body_frame.root_position(poses[ok]) - true_root[ok], axis=1)
    after = np.linalg.norm(smooth.roots[ok] - true_root[ok], axis=1)
    assert after.mean() < 0.25 * before.mean()  # a straight line through the jitter
    turn = np.abs(np.angle(np.exp(1j * (smooth.headings[ok] - 0.2))))
    assert turn.mean() < 0.25 * np.abs(heading[ok] - 0.2).mean() and turn.max() < 0.075  # worst at a run's ends
    np.testing.assert_allclose(body_frame.to_body_frame(smooth.poses[ok])[0], local[ok], atol=1e-9)
    np.testing.assert_array_equal(smooth_track(tracked, 0).poses, tracked.poses)
    # With a lead of 2 a frame's result depends on no frame more than 2 after it.
    later = tracked.poses.copy()
    later[15:] += [0.5, 0.0, 0.0]
    moved = TrackedSequence(later, tracked.roots, heading, tracked.states, tracked.confidences, 30.0, tracked.camera)
    np.testing.assert_allclose(smooth_track(moved, 5, lead=2).poses[:13], smooth_track(tracked, 5, lead=2).poses[:13])
    assert not np.allclose(smooth_track(moved, 5).poses[12], smooth_track(tracked, 5).poses[12])
    with pytest.raises(InputError, match="half_window"):
        smooth_track(tracked, -1)
    with pytest.raises(InputError, match="lead"):
        smooth_track(tracked, 3, lead=4)


def test_evaluate_tracking_modes(model_file, clip):
    _, take = clip
    bundle = ModelBundle.load(model_file)
    motion = Motion(take.poses, skeleton.JOINTS, take.fps, "short")
    fast = dict(layers=2, particles=32)
    online = evaluate_tracking(bundle, motion, **fast)
    assert online["mode"] == "online" and online["scale"] == 1.0
    both = evaluate_tracking(bundle, motion, scale=None, smooth_frames=4, **fast)
    assert both["mode"] == "offline-smoothed" and both["smooth_frames"] == 4
    assert both["scale"] != 1.0 and 0.85 <= both["scale"] <= 1.2  # estimated
    assert both["mpjpe_mm_online"] > 0 and both["mpjpe_mm"] > 0
    lagged = evaluate_tracking(bundle, motion, smooth_frames=4, smooth_lead=1, **fast)
    assert lagged["mode"] == "fixed-lag-smoothed" and lagged["smooth_lead"] == 1
    assert lagged["mpjpe_mm_online"] == online["mpjpe_mm"]  # the same tracker run, then smoothed
    with pytest.raises(InputError, match="scale"):
        evaluate_tracking(bundle, motion, scale=0.0, **fast)
    with pytest.raises(InputError, match="smooth_frames"):
        evaluate_tracking(bundle, motion, smooth_frames=-2, **fast)


def test_choose_motion_synthesises_held_out_takes():
    held_out, person = choose_motion(["synth:handshake"], synth_seed=1000)
    training = choose_motion(["synth:handshake"])[0]  # the sources' default: seed 0, the training takes
    assert person == "A" and held_out.frames == training.frames
    assert not np.allclose(held_out.positions, training.positions)
    second, _ = choose_motion(["synth:handshake"], take=1, synth_seed=1000)
    assert np.allclose(second.positions, synthesize("handshake", takes=2, seed=1000)[1].a.positions)
    with pytest.raises(InputError, match="no take 4"):
        choose_motion(["synth:handshake"], take=4)


def test_choose_motion_of_a_bvh_pair_defaults_to_person_b(shared_data):
    a_file, b_file = (str(shared_data / "cmu-mocap" / name) for name in ("20_07.bvh", "21_07.bvh"))
    b, person = choose_motion([a_file, b_file])
    assert person == "B"
    a, _ = choose_motion([a_file, b_file], person="A")
    single, person = choose_motion([b_file])
    assert person == "A" and np.allclose(single.positions, b.positions)
    assert not np.allclose(a.positions, b.positions)
    with pytest.raises(InputError, match="no person B"):
        choose_motion([b_file], person="B")


def test_sheet_draws_the_tracked_frames(model_file, clip, tmp_path, capsys):
    folder, _ = clip
    out = tmp_path / "poses.npz"
    assert main(["track", str(folder / "video.mp4"), "--model", str(model_file), "--background-clip",
                 str(folder / "empty.mp4"), *FAST, "--max-frames", "10", "--out", str(out)]) == 0
    capsys.readouterr()
    tracked = TrackedSequence.load(out)
    sheet = tracking_sheet(folder / "video.mp4", tracked, [0, 5, 9], columns=2, width=160)
    assert sheet.shape == (240, 320, 3)  # two rows of two 160x120 panels, the last one blank
    plain = tracking_sheet(folder / "video.mp4", TrackedSequence(np.full_like(tracked.poses, np.nan), tracked.roots,
                                                                 tracked.headings, tracked.states, tracked.confidences,
                                                                 tracked.fps, tracked.camera), [5], width=160)
    # The skeleton is drawn where someone was tracked (frame 5), not where no one was (frame 0).
    assert np.abs(sheet[:120, 160:].astype(int) - plain[:, :160].astype(int)).sum() > 0
    with pytest.raises(InputError, match="frame numbers"):
        tracking_sheet(folder / "video.mp4", tracked, [10])
    # The same from the command line, beside the poses.
    png = tmp_path / "sheet.png"
    assert main(["track", str(folder / "video.mp4"), "--model", str(model_file), "--background-clip",
                 str(folder / "empty.mp4"), *FAST, "--max-frames", "10", "--out", str(out),
                 "--sheet", str(png), "--sheet-frames", "0,5,9"]) == 0
    assert json_line(capsys)["sheet"] == str(png)
    np.testing.assert_array_equal(cv2.imread(str(png)), tracking_sheet(folder / "video.mp4", TrackedSequence.load(out), [0, 5, 9]))
    for extra, problem in ((["--sheet", str(png), "--sheet-frames", "0,10"], "frames [10]"),
                           (["--sheet-frames", "0,5"], "needs --sheet"),
                           (["--sheet", str(tmp_path / "sheet.jpg")], ".png")):
        assert main(["track", str(folder / "video.mp4"), "--model", str(model_file), "--max-frames", "10",
                     "--out", str(out), *extra]) == 2
        assert problem in capsys.readouterr().err


# --- bad input ------------------------------------------------------------------------------

def test_missing_video(model_file, tmp_path, capsys):
    assert main(["track", str(tmp_path / "nothing.mp4"), "--model", str(model_file), "--out", str(tmp_path / "p.npz")]) == 2
    assert "nothing.mp4" in capsys.readouterr().err
    assert main(["calibrate", str(tmp_path / "nothing.mp4"), "--out", str(tmp_path / "c.json")]) == 2
    assert "nothing.mp4" in capsys.readouterr().err


def test_model_for_another_joint_set(clip, tmp_path, capsys):
    folder, _ = clip
    upper = [skeleton.INDEX[n] for n in skeleton.JOINTS if not n.endswith(("hip", "knee", "ankle"))]
    joints = tuple(skeleton.JOINTS[i] for i in upper)
    takes = [Interaction(Motion(t.a.positions[:, upper], joints, t.fps), Motion(t.b.positions[:, upper], joints, t.fps), t.label)
             for t in synthesize("handshake", takes=2, seed=0, frames=40)]
    model = tmp_path / "upper.npz"
    train_model(takes, n_states=3).save(model)
    assert main(["track", str(folder / "video.mp4"), "--model", str(model), "--out", str(tmp_path / "p.npz")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error:") and "upper.npz" in err and "14-vertex" in err
    assert main(["eval", "tracking", "--model", str(model), "--motion", "synth:handshake", "--json"]) == 2
    assert "14-vertex" in capsys.readouterr().err


def test_broken_camera_file(model_file, clip, tmp_path, capsys):
    folder, _ = clip
    broken = tmp_path / "camera.json"
    broken.write_text('{"width": 160, "height": ')
    assert main(["track", str(folder / "video.mp4"), "--model", str(model_file), "--camera", str(broken),
                 "--out", str(tmp_path / "p.npz")]) == 2
    assert "camera.json" in capsys.readouterr().err
    broken.write_text(json.dumps({**Camera.default(160, 120).to_dict(), "fx": -1.0}))
    assert main(["track", str(folder / "video.mp4"), "--model", str(model_file), "--camera", str(broken),
                 "--out", str(tmp_path / "p.npz")]) == 2
    assert "fx" in capsys.readouterr().err


def test_other_bad_options(model_file, clip, tmp_path, capsys):
    folder, _ = clip
    video, model = str(folder / "video.mp4"), str(model_file)
    assert main(["track", video, "--model", model, "--camera", str(folder / "camera.json"), "--calibrate",
                 "--out", str(tmp_path / "p.npz")]) == 2
    assert "--calibrate" in capsys.readouterr().err
    assert main(["track", video, "--model", model, "--out", str(tmp_path / "no-folder" / "p.npz")]) == 2
    assert "does not exist" in capsys.readouterr().err
    assert main(["track", video, "--model", str(tmp_path / "missing.npz"), "--out", str(tmp_path / "p.npz")]) == 2
    assert "missing.npz" in capsys.readouterr().err
    assert main(["eval", "tracking", "--model", model, "--motion", "synth:handshake", "--size", "161x120", "--json"]) == 2
    assert "even" in capsys.readouterr().err
    assert main(["eval", "tracking", "--model", model, "--motion", str(tmp_path / "none.bvh"), "--json"]) == 2
    assert "none.bvh" in capsys.readouterr().err
    not_poses = tmp_path / "other.npz"
    np.savez(not_poses, x=np.zeros(3))
    with pytest.raises(InputError, match="not a poses file"):
        TrackedSequence.load(not_poses)


# --- calibration on a rendered video -------------------------------------------------------

def test_calibrate_command_recovers_a_rendered_camera(tmp_path, capsys):
    """A person walks from 6 m to 2.5 m away, seen by a camera 2.2 m up and pitched 16° down."""
    width, height = 320, 240
    camera = camera_from(width, height, 2.2, math.radians(16.0), 0.5 * width / math.tan(math.radians(30.0)),
                         origin=(0.0, -4.0))
    take = synthesize("handshake", takes=1, seed=11)[0]
    local = take.a.positions[::3] - skeleton.pelvis(take.a.positions[:1])[:, None] * [1, 0, 1]
    path = np.linspace(-2.0, 1.5, len(local))
    poses = local + np.stack([0.3 * np.sin(path), 0 * path, path], axis=-1)[:, None, :]
    room = procedural_room(camera, seed=1)
    rng = np.random.default_rng(0)
    video = tmp_path / "walk.mp4"
    with VideoWriter(video, 10.0, (width, height)) as writer:
        for i in range(10):
            writer.write(apply_sensor_effects(room, i / 10, rng))
        for frame, _ in render_frames(poses, camera, room, seed=2, fps=10.0):
            writer.write(frame)
    stature = skeleton.height(take.a.positions)
    out = tmp_path / "camera.json"
    assert main(["calibrate", str(video), "--stature", f"{stature:.3f}", "--background-frames", "10", "--out", str(out)]) == 0
    report = json_line(capsys)
    assert report["frames_used"] > 10 and report["video"]["width"] == width
    fitted = Camera.load(out)
    assert abs(fitted.position[1] - 2.2) < 0.15
    pitch = math.degrees(math.asin(-fitted.rotation[2, 1]))
    assert abs(pitch - 16.0) < 3.0 and abs(report["pitch_deg"] - pitch) < 0.01


# --- the targets and the real video (slow) -----------------------------------------

@pytest.mark.slow
def test_eval_tracking_on_a_held_out_synthesised_handshake(tmp_path, capsys):
    model = tmp_path / "handshake.npz"
    assert main(["train", "--data", "synth:handshake", "--out", str(model)]) == 0
    capsys.readouterr()
    assert main(["eval", "tracking", "--model", str(model), "--motion", "synth:handshake", "--json"]) == 0
    result = json_line(capsys)
    assert result["frames"] == 150 and result["layers"] == 10 and result["particles"] == 256
    assert result["mpjpe_mm"] <= 100  # the target (measured: 41 mm)
    assert result["pck_150mm"] > 0.8 and result["root_error_mm"] < 100


@pytest.mark.slow
def test_eval_tracking_on_the_cmu_march(shared_data, tmp_path, capsys):
    a_file, b_file = (str(shared_data / "cmu-mocap" / name) for name in ("20_07.bvh", "21_07.bvh"))
    model = tmp_path / "march.npz"
    assert main(["train", "--data", a_file, b_file, "--out", str(model)]) == 0
    capsys.readouterr()
    assert main(["eval", "tracking", "--model", str(model), "--motion", a_file, b_file, "--json"]) == 0
    result = json_line(capsys)
    assert result["person"] == "B" and result["frames"] == 61 and result["tracked_frames"] == 61
    # Not the 100 mm target, which this model does not reach: measured 182 mm, PCK 0.51, root
    # 112 mm (tracker seeds 0-8: 158-214 mm, 0.43-0.53, 104-130 mm; docs/tracking-eval.md); the
    # bounds are about 1.5x this run's figures.
    assert 0 < result["mpjpe_mm"] < 260 and result["pck_150mm"] > 0.33 and result["root_error_mm"] < 170


@pytest.mark.slow
def test_real_video_calibrates_and_tracks(shared_data, model_file, tmp_path, capsys):
    video = shared_data / "video" / "one-by-one-person-detection.mp4"
    camera = tmp_path / "camera.json"
    assert main(["calibrate", str(video), "--out", str(camera)]) == 0
    report = json_line(capsys)
    # docs/tracking-eval.md: 2.19 +- 0.22 m up, pitched 29.5 +- 4.9 deg down (the fit's standard errors); within 1.5x that.
    assert abs(report["height_m"] - 2.19) < 0.33 and abs(report["pitch_deg"] - 29.0) < 7.5 and report["frames_used"] > 100
    out = tmp_path / "poses.npz"
    assert main(["track", str(video), "--model", str(model_file), "--camera", str(camera), "--max-frames", "120",
                 "--out", str(out)]) == 0
    summary = json_line(capsys)
    assert summary["frames"] == 120 and summary["tracked_frames"] > 50
    poses = TrackedSequence.load(out).poses
    tracked = poses[np.isfinite(poses).all(axis=(1, 2))]
    # Standing on the floor, upright, about the model's height, in front of the camera.
    assert np.median(np.minimum(tracked[:, skeleton.INDEX["left_ankle"], 1], tracked[:, skeleton.INDEX["right_ankle"], 1])) < 0.2
    assert 1.3 < np.median(tracked[:, skeleton.INDEX["head"], 1]) < 2.1
