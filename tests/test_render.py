"""The ray-caster: pixels, colours from the USD, occlusion, and clear errors for bad files."""

import math

import numpy as np
import pytest

from warpdem.cli import main
from warpdem.io.render import FIELD_OF_VIEW, Trajectory, frame_camera, make_frame, render_frame
from warpdem.io.usd import write_trajectory

RED, BLUE = (0.9, 0.1, 0.1), (0.1, 0.2, 0.9)


def write(path, positions, radii, species, frames=1, origin=(0.0, 0.0, 0.0)):
    positions = np.asarray(positions, dtype=np.float32)
    n = len(radii)
    write_trajectory(path, frame_times=np.arange(frames) * 0.1, positions=np.repeat(positions[None], frames, axis=0),
                     orientations=np.tile([0.0, 0.0, 0.0, 1.0], (frames, n, 1)), radii=np.asarray(radii),
                     ids=range(n), species_index=species, species_names=["red", "blue"], species_colors=[RED, BLUE],
                     fps=10.0, gravity=(0, 0, -9.81), parameters={"test": True}, origin=origin)
    return path


def picture(path, eye, width=201, height=201, target=(0.0, 0.0, 0.0)):
    trajectory = Trajectory(path)
    frame, _ = make_frame(trajectory, 0, "species")
    camera = frame_camera(np.asarray(eye, dtype=float), np.asarray(target, dtype=float), 1.0, trajectory.axis,
                          trajectory.up, width, height)
    return render_frame(frame, camera, width, height, "cpu", shadows=False)


def pixel_angles(width, height):
    """Angle (rad) between each pixel's ray and the view direction (pinhole camera)."""
    focal = (height / 2) / math.tan(FIELD_OF_VIEW / 2)
    x = np.arange(width) + 0.5 - width / 2
    y = np.arange(height) + 0.5 - height / 2
    return np.arctan(np.hypot(*np.meshgrid(x, y)) / focal)


def test_sphere_covers_the_expected_pixels_with_its_species_colour(tmp_path):
    # A sphere of radius r seen from distance d fills the cone of half-angle asin(r/d). Pixels whose
    # rays lie 1.5 pixels inside it show the sphere, 1.5 pixels outside show the background.
    path = write(tmp_path / "one.usda", [[0.0, 0.0, 0.0]], [0.01], [0])
    pixels, index = picture(path, [0.0, 0.1, 0.0])
    angle = pixel_angles(201, 201)
    edge = math.asin(0.01 / 0.1)
    pixel = math.atan(1.0 / ((201 / 2) / math.tan(FIELD_OF_VIEW / 2)))
    inside, outside = angle < edge - 1.5 * pixel, angle > edge + 1.5 * pixel
    assert np.all(index[inside] == 0) and np.all(index[outside] == -1)
    assert np.allclose(pixels[outside], 1.0)  # white background
    hit = pixels[inside]
    # Lambert shading scales the species colour: every lit pixel is a multiple of RED
    scale = hit[:, 0] / RED[0]
    assert np.allclose(hit, scale[:, None] * np.array(RED), atol=1e-5)
    assert scale.max() > 0.8


def test_nearer_sphere_hides_the_farther_one(tmp_path):
    # red (small, near the camera) in front of blue (large, behind): the centre shows red, the
    # ring outside red's silhouette but inside blue's shows blue.
    path = write(tmp_path / "two.usda", [[0.0, 0.03, 0.0], [0.0, -0.03, 0.0]], [0.008, 0.02], [0, 1])
    pixels, index = picture(path, [0.0, 0.15, 0.0])
    angle = pixel_angles(201, 201)
    red_edge = math.asin(0.008 / 0.12)
    blue_edge = math.asin(0.02 / 0.18)
    pixel = math.atan(1.0 / ((201 / 2) / math.tan(FIELD_OF_VIEW / 2)))
    assert np.all(index[angle < red_edge - 1.5 * pixel] == 0)
    ring = (angle > red_edge + 1.5 * pixel) & (angle < blue_edge - 1.5 * pixel)
    assert ring.any() and np.all(index[ring] == 1)
    assert np.all(pixels[ring][:, 2] > pixels[ring][:, 0])  # blue


def test_render_command_writes_frames_and_gif(tmp_path):
    path = write(tmp_path / "anim.usdc", [[0.0, 0.0, 0.0], [0.03, 0.0, 0.0]], [0.01, 0.01], [0, 1], frames=3)
    out = tmp_path / "frames"
    assert main(["render", str(path), "--out", str(out), "--width", "64", "--height", "48", "--gif",
                 str(tmp_path / "a.gif"), "--quiet", "--camera", "iso", "--color-by", "id"]) == 0
    assert sorted(p.name for p in out.glob("*.png")) == ["frame_00000.png", "frame_00001.png", "frame_00002.png"]
    from PIL import Image

    assert Image.open(out / "frame_00000.png").size == (64, 48)
    assert Image.open(tmp_path / "a.gif").n_frames == 3


@pytest.mark.parametrize("case", ["missing", "garbage", "no grains", "bad frames", "bad camera"])
def test_bad_input_gives_a_clear_error(case, tmp_path, capsys):
    path = tmp_path / "t.usda"
    args = []
    if case == "garbage":
        path.write_text("this is not USD\n")
    elif case == "no grains":
        from pxr import Usd, UsdGeom

        stage = Usd.Stage.CreateNew(str(path))
        UsdGeom.Xform.Define(stage, "/World")
        stage.GetRootLayer().Save()
    elif case in ("bad frames", "bad camera"):
        write(path, [[0.0, 0.0, 0.0]], [0.01], [0])
        args = ["--frames", "7"] if case == "bad frames" else ["--camera", "top"]
    assert main(["render", str(path), "--out", str(tmp_path / "o"), "--quiet", *args]) == 2
    message = capsys.readouterr().err.strip().splitlines()[-1]
    assert message.startswith("warpdem: error:") and "Traceback" not in message
    expected = {"missing": "no such USD trajectory", "garbage": "not a USD file", "no grains": "/World/Grains",
                "bad frames": "--frames", "bad camera": "--camera"}[case]
    assert expected in message, message


def test_a_scene_far_from_the_origin_renders_as_it_does_at_the_origin(tmp_path):
    """The two spheres of the occlusion test 1e4 m from the origin on every axis (a kiln's far
    end), camera with them: the trajectory's double origin and the camera-relative ray casts keep
    the picture; float32 world coordinates there (1e-3 m apart) would not."""
    far = np.array([1.0e4, -1.0e4, 1.0e4])
    near_path = write(tmp_path / "near.usda", [[0.0, 0.03, 0.0], [0.0, -0.03, 0.0]], [0.008, 0.02], [0, 1])
    far_path = write(tmp_path / "far.usda", [[0.0, 0.03, 0.0], [0.0, -0.03, 0.0]], [0.008, 0.02], [0, 1], origin=far)
    near_pixels, near_index = picture(near_path, [0.0, 0.15, 0.0])
    far_pixels, far_index = picture(far_path, far + [0.0, 0.15, 0.0], target=far)
    assert (near_index >= 0).sum() > 1000
    # A pixel's ray may graze a silhouette differently by the camera's float64 rounding at 1e4 m
    # (1e-12 m against pixels of 1e-3 m): at most a few edge pixels.
    assert (near_index != far_index).sum() <= 5
    same = near_index == far_index
    assert np.abs(near_pixels[same] - far_pixels[same]).max() < 1e-3
