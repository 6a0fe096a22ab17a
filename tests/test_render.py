"""The cone-body renderer, the procedural room and ``vfriend render-actor``."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from pipeline import skeleton
from pipeline.errors import InputError
from pipeline.mocap import native
from pipeline.motion import Interaction, Motion
from pipeline.vision import render, scene
from pipeline.vision.camera import Camera
from service.cli import main

I = skeleton.INDEX


def _reaching_pose(root=(0.0, 0.0), heading=-np.pi / 2, height=1.75) -> np.ndarray:
    """Standing, the right arm reaching forward at chest height (facing the camera by default)."""
    pose = skeleton.rest_pose(height, root=root, heading=heading)
    forward = skeleton.facing(pose)
    shoulder = pose[I["right_shoulder"]]
    pose[I["right_elbow"]] = shoulder + 0.28 * forward - [0, 0.05, 0]
    pose[I["right_wrist"]] = shoulder + 0.55 * forward
    return pose


def _walk(frames: int = 12, height: float = 1.75) -> np.ndarray:
    """A short made-up motion: the person slides along x swinging the legs, ``(T, 14, 3)``."""
    poses = []
    for t in range(frames):
        pose = skeleton.rest_pose(height, root=(-0.4 + 0.06 * t, 0.1), heading=0.0)
        swing = 0.25 * np.sin(t / 2.0)
        pose[I["left_ankle"], 0] += swing
        pose[I["right_ankle"], 0] -= swing
        pose[I["left_knee"], 0] += swing / 2
        pose[I["right_knee"], 0] -= swing / 2
        poses.append(pose)
    return np.array(poses)


@pytest.fixture(scope="module")
def camera() -> Camera:
    return Camera.default(320, 240)


@pytest.fixture(scope="module")
def room(camera) -> np.ndarray:
    return scene.procedural_room(camera, seed=3)


# --- the body ----------------------------------------------------------------------------------

def test_rendered_mask_is_the_projected_silhouette(camera, room):
    for pose in (_reaching_pose(), _walk()[5], skeleton.rest_pose(1.6, root=(0.7, -0.5), heading=2.0)):
        image, mask, depth = render.render_body(room, pose, camera)
        assert image.shape == room.shape and image.dtype == np.uint8
        np.testing.assert_array_equal(mask, render.project_silhouette(pose, camera))
        assert mask.sum() > 800  # a person of 1.6-1.75 m about 4.5 m away at 320x240, even side on
        assert np.isfinite(depth[mask]).all() and np.isinf(depth[~mask]).all()
        # Only the person's pixels changed.
        assert (image[~mask] == room[~mask]).all()
        assert (np.abs(image[mask].astype(int) - room[mask]).sum(axis=1) > 0).mean() > 0.95


def test_depth_is_the_distance_to_the_body_surface(camera, room):
    pose = _reaching_pose()
    _, mask, depth = render.render_body(room, pose, camera)
    uv, z = camera.project(pose)
    for joint in ("right_wrist", "neck", "left_knee"):
        u, v = np.round(uv[I[joint]]).astype(int)
        assert mask[v, u]
        # The front surface is nearer than the joint centre by less than the limb's radius.
        assert z[I[joint]] - 0.12 < depth[v, u] < z[I[joint]]
    # Across a limb the surface bulges toward the camera: the axis is the nearest line.
    u, v = np.round(uv[I["left_knee"]]).astype(int)
    row = depth[v, u - 6 : u + 7]
    assert np.argmin(row) in (5, 6, 7) and row[np.isfinite(row)].max() > row.min() + 0.01


def test_the_body_occludes_itself(camera, room):
    """The arm reaching toward the camera is drawn over the torso, not under it."""
    pose = _reaching_pose()
    _, mask, depth = render.render_body(room, pose, camera)
    uv, z = camera.project(pose)
    u, v = np.round(uv[I["right_wrist"]]).astype(int)
    torso_depth = z[I["neck"]]
    assert depth[v, u] < torso_depth - 0.3
    # Without the arm the same pixel is the torso, much farther away.
    lowered = skeleton.rest_pose(1.75, heading=-np.pi / 2)
    _, mask_low, depth_low = render.render_body(room, lowered, camera)
    assert mask_low[v, u] and depth_low[v, u] > depth[v, u] + 0.3


def test_a_nearer_person_occludes_a_farther_one_in_either_order(camera, room):
    near = skeleton.rest_pose(1.75, root=(0.1, 1.2), heading=0.0)
    far = skeleton.rest_pose(1.75, root=(0.0, -1.2), heading=0.0)
    img_nf, mask_n, depth_n = render.render_body(room, near, camera)
    img_nf, mask_f_after, depth_nf = render.render_body(img_nf, far, camera, depth_buffer=depth_n)
    img_fn, mask_f, depth_f = render.render_body(room, far, camera)
    img_fn, mask_n_after, depth_fn = render.render_body(img_fn, near, camera, depth_buffer=depth_f)
    overlap = render.project_silhouette(near, camera) & render.project_silhouette(far, camera)
    assert overlap.sum() > 150
    assert not (mask_f_after & overlap).any()  # the far person is hidden where the near one is
    np.testing.assert_array_equal(mask_n_after, mask_n)  # the near person is drawn whole
    np.testing.assert_array_equal(img_nf, img_fn)  # the z-buffer makes the order irrelevant
    np.testing.assert_array_equal(depth_nf, depth_fn)
    assert (depth_nf[overlap] == depth_n[overlap]).all() and (depth_f[overlap] > depth_n[overlap] + 2.0).all()


def test_mask_height_matches_projected_crown_to_ankle(camera):
    for cam in (camera, Camera.default(640, 480)):
        pose = skeleton.rest_pose(1.8, root=(0.3, 0.2), heading=-0.4)
        mask = render.project_silhouette(pose, cam)
        rows = np.nonzero(mask.any(axis=1))[0]
        uv, z = cam.project(pose)
        crown_v = uv[I["head"], 1]
        ankle_v = uv[[I["left_ankle"], I["right_ankle"]], 1].max()
        ankle_radius_px = cam.fy * skeleton.cone_radii(1.8)[-1, 1] / z[I["left_ankle"]]
        assert abs(rows[0] - crown_v) <= 1.5  # the crown is the top of the head sphere
        assert abs(rows[-1] - (ankle_v + ankle_radius_px)) <= 1.5  # the ankle's cap
        assert abs((rows[-1] - rows[0]) - (ankle_v - crown_v)) <= 3 * cam.width / 320


def test_shading_is_lit_from_the_light_side(camera, room):
    pose = skeleton.rest_pose(1.75, heading=-np.pi / 2)  # facing the camera
    from_right, mask, _ = render.render_body(room, pose, camera, light_dir=(1.0, 0.3, 0.3))
    from_left, _, _ = render.render_body(room, pose, camera, light_dir=(-1.0, 0.3, 0.3))
    cols = np.nonzero(mask.any(axis=0))[0]
    middle = (cols[0] + cols[-1]) // 2
    right_half = mask.copy()
    right_half[:, :middle] = False
    left_half = mask & ~right_half
    lum_r = from_right.astype(float).sum(2)
    lum_l = from_left.astype(float).sum(2)
    assert lum_r[right_half].mean() > lum_r[left_half].mean() + 15
    assert lum_l[left_half].mean() > lum_l[right_half].mean() + 15


def test_clothes_and_skin(camera):
    colours = render.BodyColours(shirt=(200, 30, 30), trousers=(30, 30, 200), skin=(240, 200, 170))
    pose = skeleton.rest_pose(1.75, heading=-np.pi / 2)
    image, mask, _ = render.render_body(np.zeros((240, 320, 3), np.uint8), pose, camera, colours)
    uv, _ = camera.project(pose)

    def colour_at(point):
        u, v = np.round(camera.project(point)[0]).astype(int)
        return image[v, u].astype(int)  # BGR

    chest = colour_at(0.5 * (pose[I["neck"]] + skeleton.pelvis(pose)) + [0, 0.1, 0])
    assert chest[2] > 2 * chest[0]  # red shirt
    knee = colour_at(pose[I["left_knee"]])
    assert knee[0] > 2 * knee[2]  # blue trousers
    hand = colour_at(pose[I["left_wrist"]])
    assert hand[2] > hand[0] and hand[1] > 0.6 * hand[2]  # skin


def test_bad_render_inputs_raise_input_error(camera, room):
    with pytest.raises(InputError, match="pose"):
        render.render_body(room, np.zeros((8, 3)), camera)
    with pytest.raises(InputError, match="image"):
        render.render_body(room[:10], skeleton.rest_pose(), camera)
    with pytest.raises(InputError, match="depth_buffer"):
        render.render_body(room, skeleton.rest_pose(), camera, depth_buffer=np.zeros((3, 3)))
    with pytest.raises(InputError, match="motion"):
        render.render_actor(np.zeros((4, 8, 3)), camera)


# --- the shadow --------------------------------------------------------------------------------

def test_shadow_darkens_only_floor_and_keeps_chromaticity(camera):
    plain = np.empty((240, 320, 3), np.uint8)
    plain[:] = (90, 140, 200)  # BGR
    pose = skeleton.rest_pose(1.75, root=(0.0, 0.0), heading=0.0)
    shaded = render.soft_shadow(plain, pose, camera, strength=0.45)
    ratio = shaded.astype(float).sum(2) / plain.astype(float).sum(2)
    darkened = ratio < 0.995
    assert darkened.sum() > 200
    assert ratio.min() < 0.7  # the core of the shadow is darkened by close to the strength
    assert ratio.min() >= 0.55 - 0.01
    # Only pixels whose ray meets the floor in front of the camera.
    v, u = np.nonzero(darkened)
    floor = camera.back_project_floor(np.stack([u, v], -1).astype(float))
    assert (camera.to_camera(floor)[:, 2] > 0).all()
    # Away from the light (+x, +z): behind and to the left of the person on the floor.
    weights = 1 - ratio[v, u]
    centre = (floor * weights[:, None]).sum(0) / weights.sum()
    assert centre[0] < -0.1 and centre[2] < -0.2
    # Chromaticity kept: channel ratios as in the original.
    strong = ratio < 0.8
    pixels = shaded[strong].astype(float)
    np.testing.assert_allclose(pixels[:, 0] / pixels[:, 1], 90 / 140, atol=0.03)
    np.testing.assert_allclose(pixels[:, 2] / pixels[:, 1], 200 / 140, atol=0.03)


def test_shadow_never_touches_the_body(camera, room):
    pose = _walk()[3]
    with_shadow = render.render_body(render.soft_shadow(room, pose, camera), pose, camera)
    without = render.render_body(room, pose, camera)
    mask = without[1]
    np.testing.assert_array_equal(with_shadow[0][mask], without[0][mask])
    changed = (with_shadow[0] != without[0]).any(axis=2)
    assert changed.sum() > 100 and not (changed & mask).any()


# --- the room and the camera's sensor ---------------------------------------------------------

def test_room_is_deterministic_and_seeded(camera, room):
    assert room.shape == (240, 320, 3) and room.dtype == np.uint8
    np.testing.assert_array_equal(room, scene.procedural_room(camera, seed=3))
    assert np.abs(room.astype(int) - scene.procedural_room(camera, seed=4)).mean() > 2


def test_room_floor_meets_the_back_wall_where_the_camera_projects_it(camera, room):
    # Along the image's middle column, the back wall's base projects to one row: below it wood
    # (red well above blue), just above it the pale skirting board.
    (u, v_base), _ = camera.project(np.array([0.0, 0.0, scene.BACK_WALL_Z]))
    u, v_base = int(round(u)), int(round(v_base))
    floor = room[v_base + 3 : v_base + 8, u - 3 : u + 3].reshape(-1, 3).astype(float)
    skirting = room[v_base - 2, u - 3 : u + 3].astype(float)
    wall = room[v_base - 30, u - 3 : u + 3].astype(float)
    assert (floor[:, 2] - floor[:, 0]).mean() > 30
    assert skirting.mean() > floor.mean() + 40 and abs(skirting[:, 2] - skirting[:, 0]).mean() < 20
    assert wall.mean() > floor.mean()


def test_sensor_effects(room):
    rng = np.random.default_rng(0)
    np.testing.assert_array_equal(scene.apply_sensor_effects(room, 5.0, rng, drift=0.0, noise_sigma=0.0), room)
    noisy = scene.apply_sensor_effects(room, 0.0, np.random.default_rng(1), drift=0.0, noise_sigma=2.5)
    diff = noisy.astype(float) - room
    assert abs(diff.mean()) < 0.1 and 2.2 < diff.std() < 2.8
    gains = [scene.lighting_gain(t, 0.03) for t in np.linspace(0, 60, 600)]
    assert scene.lighting_gain(0.0, 0.03) == 1.0
    assert 0.97 <= min(gains) < 0.985 and 1.015 < max(gains) <= 1.03
    assert np.abs(np.diff(gains)).max() < 0.002  # slow: under 0.2 % per 0.1 s
    bright = scene.apply_sensor_effects(room, 5.0, rng, drift=0.03, noise_sigma=0.0)
    expected = np.clip(room * scene.lighting_gain(5.0, 0.03) + 0.5, 0, 255).astype(np.uint8)
    assert np.abs(bright.astype(int) - expected).max() <= 1


# --- a whole clip ------------------------------------------------------------------------------

def test_render_actor_clip(camera):
    motion = _walk(8)
    clip = render.render_actor(motion, camera, seed=2, noise_sigma=2.0, drift=0.0)
    assert clip.frames.shape == (8, 240, 320, 3) and clip.frames.dtype == np.uint8
    assert clip.masks.shape == (8, 240, 320) and clip.masks.dtype == bool
    np.testing.assert_array_equal(clip.poses, motion)
    np.testing.assert_array_equal(clip.background, scene.procedural_room(camera, seed=2))
    stature = skeleton.height(motion)
    for t in (0, 7):
        np.testing.assert_array_equal(clip.masks[t], render.project_silhouette(motion[t], camera, stature))
    # Far from the person and the shadow, a frame is the background plus sensor noise.
    far = np.ones((240, 320), bool)
    far[40:, 60:260] = False
    diff = clip.frames[:, far].astype(float) - clip.background[far]
    assert abs(diff.mean()) < 0.2 and 1.6 < diff.std() < 2.4
    # The same seed gives the same clip; another seed other noise.
    again = render.render_actor(motion[:2], camera, seed=2, noise_sigma=2.0, drift=0.0)
    np.testing.assert_array_equal(again.frames, clip.frames[:2])


def test_centre_on_floor():
    motion = _walk(6) + [5.0, 0.0, -3.0]
    centred, offset = render.centre_on_floor(motion)
    assert offset[1] == 0.0 and offset[0] == pytest.approx(-5.0 - skeleton.pelvis(_walk(6))[:, 0].mean())
    np.testing.assert_allclose(skeleton.pelvis(centred).mean(0)[[0, 2]], 0.0, atol=1e-12)
    np.testing.assert_allclose(centred - motion, np.broadcast_to(offset, motion.shape))


# --- the command -------------------------------------------------------------------------------

def _write_interactions(path, joints, positions_a, positions_b):
    a = Motion(positions_a, joints, 30.0, "a")
    b = Motion(positions_b, joints, 30.0, "b")
    native.save_interactions(path, [Interaction(a, b, "test", "take0")])


def _check_render_output(out, frames, size):
    width, height = size
    assert {p.name for p in out.iterdir()} >= {"video.mp4", "masks", "truth.npz", "camera.json", "background.png"}
    capture = cv2.VideoCapture(str(out / "video.mp4"))
    decoded = []
    while True:
        ok, frame = capture.read()
        if not ok:
            break
        decoded.append(frame)
    capture.release()
    assert len(decoded) == frames and decoded[0].shape == (height, width, 3)
    masks = sorted((out / "masks").glob("*.png"))
    assert [m.name for m in masks] == [f"{i:06d}.png" for i in range(frames)]
    truth = np.load(out / "truth.npz", allow_pickle=False)
    poses = truth["poses"]
    assert poses.shape == (frames, 14, 3) and tuple(truth["joints"]) == skeleton.JOINTS
    camera = Camera.load(out / "camera.json")
    assert (camera.width, camera.height) == (width, height)
    # The truth is consistent with the camera: the masks are the truth poses' silhouettes.
    stature = float(truth["stature"])
    for i in (0, frames - 1):
        mask = cv2.imread(str(masks[i]), cv2.IMREAD_GRAYSCALE)
        assert set(np.unique(mask)) <= {0, 255}
        np.testing.assert_array_equal(mask > 127, render.project_silhouette(poses[i], camera, stature))
    background = cv2.imread(str(out / "background.png"))
    assert background.shape == (height, width, 3)
    # The video shows the person where the masks say (a lossy codec: compare means).
    person = cv2.imread(str(masks[0]), cv2.IMREAD_GRAYSCALE) > 127
    difference = np.abs(decoded[0].astype(float) - background).sum(2)
    assert difference[person].mean() > 3 * difference[~person].mean()
    return truth


def test_render_actor_command_on_a_native_file(tmp_path, capsys):
    motion = _walk(10) + [3.0, 0.0, 2.0]  # away from the camera's view until re-centred
    _write_interactions(tmp_path / "take.npz", skeleton.JOINTS, motion, _walk(10))
    out = tmp_path / "render"
    assert main(["render-actor", "--motion", str(tmp_path / "take.npz"), "--size", "160x120", "--out", str(out)]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["frames"] == 10
    truth = _check_render_output(out, 10, (160, 120))
    np.testing.assert_allclose(truth["poses"], motion + truth["offset"])
    assert truth["offset"] == pytest.approx([-3.0 - skeleton.pelvis(_walk(10))[:, 0].mean(), 0.0,
                                             -2.0 - skeleton.pelvis(_walk(10))[:, 2].mean()])
    assert float(truth["fps"]) == 30.0 and str(truth["person"]) == "A"


def test_render_actor_command_with_a_background_image(tmp_path):
    motion = _walk(4)
    _write_interactions(tmp_path / "take.npz", skeleton.JOINTS, motion, motion + [1.0, 0, 0])
    picture = np.zeros((100, 150, 3), np.uint8)
    picture[:, :, 1] = 180
    cv2.imwrite(str(tmp_path / "bg.png"), picture)
    out = tmp_path / "render"
    assert main(["render-actor", "--motion", str(tmp_path / "take.npz"), "--person", "B", "--background",
                 str(tmp_path / "bg.png"), "--out", str(out)]) == 0
    background = cv2.imread(str(out / "background.png"))
    assert background.shape == (240, 320, 3) and (background == (0, 180, 0)).all()
    truth = np.load(out / "truth.npz", allow_pickle=False)
    np.testing.assert_allclose(truth["poses"], motion + [1.0, 0, 0] + truth["offset"])


@pytest.mark.slow
def test_render_actor_command_on_synth_handshake(tmp_path):
    pytest.importorskip("pipeline.mocap.synth", reason="needs the procedural synthesiser (pipeline.mocap.synth)")
    from pipeline.mocap.sources import load_clips

    out = tmp_path / "render"
    assert main(["render-actor", "--motion", "synth:handshake", "--take", "1", "--out", str(out)]) == 0
    take = load_clips(["synth:handshake"])[1]
    truth = _check_render_output(out, take.frames, (320, 240))
    np.testing.assert_allclose(truth["poses"], take.a.positions + truth["offset"])


@pytest.mark.needs_shared_data
def test_render_actor_command_on_a_cmu_pair(tmp_path, shared_data):
    pair = [str(shared_data / "cmu-mocap" / "20_05.bvh"), str(shared_data / "cmu-mocap" / "21_05.bvh")]
    out = tmp_path / "render"
    assert main(["render-actor", "--motion", *pair, "--person", "B", "--out", str(out)]) == 0
    truth = np.load(out / "truth.npz", allow_pickle=False)
    np.testing.assert_allclose(skeleton.pelvis(truth["poses"]).mean(0)[[0, 2]], 0.0, atol=1e-9)
    masks = sorted((out / "masks").glob("*.png"))
    assert len(masks) == len(truth["poses"])
    assert all((cv2.imread(str(m), cv2.IMREAD_GRAYSCALE) > 0).sum() > 300 for m in masks[::10])  # in view


def test_render_actor_command_rejects_bad_input(tmp_path, capsys):
    missing = tmp_path / "nothing.npz"
    assert main(["render-actor", "--motion", str(missing), "--out", str(tmp_path / "o1")]) == 2
    assert "nothing.npz" in capsys.readouterr().err

    upper = ("torso", "head", "left_shoulder", "left_elbow", "left_wrist", "right_shoulder", "right_elbow", "right_wrist")
    positions = np.random.default_rng(0).normal(size=(5, 8, 3))
    _write_interactions(tmp_path / "upper.npz", upper, positions, positions)
    assert main(["render-actor", "--motion", str(tmp_path / "upper.npz"), "--out", str(tmp_path / "o2")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and "8 joints" in err and "legs" in err

    _write_interactions(tmp_path / "take.npz", skeleton.JOINTS, _walk(3), _walk(3))
    assert main(["render-actor", "--motion", str(tmp_path / "take.npz"), "--take", "5", "--out", str(tmp_path / "o3")]) == 2
    assert "no take 5" in capsys.readouterr().err
    (tmp_path / "bad.png").write_bytes(b"not an image")
    assert main(["render-actor", "--motion", str(tmp_path / "take.npz"), "--background", str(tmp_path / "bad.png"),
                 "--out", str(tmp_path / "o4")]) == 2
    assert "bad.png" in capsys.readouterr().err

    assert main(["render-actor", "--motion", str(tmp_path / "take.npz"), "--size", "161x121", "--out", str(tmp_path / "o6")]) == 2
    assert "even" in capsys.readouterr().err

    with pytest.raises(SystemExit) as exc:
        main(["render-actor", "--motion", str(tmp_path / "take.npz"), "--size", "320by240", "--out", str(tmp_path / "o5")])
    assert exc.value.code == 2
    assert "WIDTHxHEIGHT" in capsys.readouterr().err


@pytest.mark.needs_shared_data
def test_a_single_bvh_has_no_person_b(tmp_path, shared_data, capsys):
    path = str(shared_data / "cmu-mocap" / "18_01.bvh")
    assert main(["render-actor", "--motion", path, "--person", "B", "--out", str(tmp_path / "o")]) == 2
    assert "no person B" in capsys.readouterr().err


def test_body_depth_is_the_renderers_depth(camera, room):
    pose = _reaching_pose(root=(0.4, 0.3))
    _, mask, depth = render.render_body(room, pose, camera)
    np.testing.assert_array_equal(render.body_depth(pose, camera), depth)
    # Used as a depth buffer it hides exactly the parts behind that body.
    behind = skeleton.rest_pose(1.75, root=(0.3, -1.0))
    _, hidden_mask, _ = render.render_body(room, behind, camera, depth_buffer=render.body_depth(pose, camera))
    np.testing.assert_array_equal(hidden_mask, render.project_silhouette(behind, camera) & ~mask)
