"""Off-screen pictures of USD trajectories, ray-cast with Warp on the CPU or a GPU.

    warpdem render runs/rotating_drum/trajectory.usdc --out runs/rotating_drum/frames --gif drum.gif

Reads the trajectory with usd-core (``/World/Grains`` and ``/World/Drum/WallSpheres``, see
``warpdem.io.usd``; any PointInstancer of spheres laid out so works), builds a BVH over the
spheres of each frame and casts one ray per pixel (``kernels/raycast.py``): Lambert shading with a
light beside the camera, ambient light and shadows. Colours: per species (the prototypes'
displayColor), by speed (from consecutive frames, with a colour bar) or by id. The default camera
looks down the drum axis and frames everything in view.
"""

from __future__ import annotations

import colorsys
import io
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import warp as wp

from warpdem.errors import SceneError
from warpdem.io.inputs import read_bytes
from warpdem.io.files import write_atomic
from warpdem.kernels.raycast import render_spheres

CAMERAS = ("axis", "side", "iso")
COLOR_MODES = ("species", "speed", "id")
BACKGROUND = (1.0, 1.0, 1.0)
WALL_COLOR = (0.62, 0.64, 0.68)
MESH_COLOR = (0.50, 0.54, 0.62)
"""Mesh walls (lifters, STL walls): a little bluer than the wall spheres."""
FIELD_OF_VIEW = math.radians(30.0)
"""Vertical field of view of the perspective camera."""


@dataclass
class Camera:
    eye: np.ndarray
    forward: np.ndarray
    right: np.ndarray
    up: np.ndarray
    half_width: float
    """Half the image plane's width at distance 1 (perspective) or in m (orthographic)."""
    half_height: float
    orthographic: bool = False


@dataclass
class Frame:
    time: float
    center: np.ndarray
    """(S, 3) sphere centres, m: grains first, then wall spheres."""
    radius: np.ndarray
    color: np.ndarray
    """(S, 3) in 0..1."""
    grains: int
    mesh_vertices: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    """Every mesh wall's vertices at the frame, world, m (V, 3)."""
    mesh_triangles: np.ndarray = field(default_factory=lambda: np.zeros((0, 3), dtype=np.int32))
    """(T, 3) indices into ``mesh_vertices``."""


class Trajectory:
    """A USD trajectory opened for rendering: frame times, grains, wall spheres, drum axis."""

    def __init__(self, path):
        self.path = Path(path)
        read_bytes(self.path, what="USD trajectory", limit=0)  # (exists, a regular file, readable)
        try:
            from pxr import Tf, Usd, UsdGeom
        except ImportError:  # pragma: no cover - usd-core is a dependency
            raise SceneError("reading USD needs usd-core (pip install usd-core)", file=str(self.path)) from None
        try:
            self.stage = Usd.Stage.Open(str(self.path))
        except Tf.ErrorException as error:
            first = str(error).strip().splitlines()[-1].strip() if str(error).strip() else "unreadable"
            raise SceneError(f"not a USD file usd-core can open ({first})", file=str(self.path)) from None
        if self.stage is None:
            raise SceneError("not a USD file usd-core can open", file=str(self.path))
        prim = self.stage.GetPrimAtPath("/World/Grains")
        if not prim or not prim.IsA(UsdGeom.PointInstancer):
            raise SceneError("has no grains: expected a PointInstancer at /World/Grains (as warpdem writes)",
                             file=str(self.path))
        self.grains = UsdGeom.PointInstancer(prim)
        self.UsdGeom = UsdGeom
        start, end = self.stage.GetStartTimeCode(), self.stage.GetEndTimeCode()
        self.frame_count = int(round(end - start)) + 1 if self.grains.GetPositionsAttr().GetNumTimeSamples() else 1
        self.start = int(round(start))
        times = prim.GetAttribute("warpdem:frameTimes")
        self.times = np.asarray(times.Get()) if times and times.Get() is not None else (
            np.arange(self.frame_count) / max(self.stage.GetTimeCodesPerSecond(), 1e-12))
        self.species = np.asarray(self.grains.GetProtoIndicesAttr().Get(), dtype=np.int64)
        self.ids = np.asarray(self.grains.GetIdsAttr().Get() or np.arange(len(self.species)), dtype=np.int64)
        scales = self.grains.GetScalesAttr().Get()
        self.radii = np.asarray(scales, dtype=np.float64)[:, 0] if scales is not None else np.full(len(self.species), 1.0)
        self.species_colors, self.species_names = [], []
        for target in self.grains.GetPrototypesRel().GetTargets():
            proto = self.stage.GetPrimAtPath(target)
            color = UsdGeom.Gprim(proto).GetDisplayColorAttr().Get() if proto else None
            self.species_colors.append(tuple(color[0]) if color else (0.8, 0.5, 0.2))
            name = proto.GetCustomDataByKey("warpdem:species") if proto else None
            self.species_names.append(str(name) if name else target.name)
        if self.species.size and self.species.max() >= len(self.species_colors):
            raise SceneError("protoIndices point past the prototypes of /World/Grains", file=str(self.path))
        data = self.stage.GetRootLayer().customLayerData.get("warpdem", {})
        self.axis = np.array(_json_list(data.get("drum.axis"), [0.0, 1.0, 0.0]), dtype=np.float64)
        self.drum_center = np.array(_json_list(data.get("drum.center"), None) or [np.nan] * 3, dtype=np.float64)
        self.drum_radius = float(data.get("drum.radius", 0.0) or 0.0)
        self.period = float(data.get("drum.length", 0.0)) if data.get("drum.ends") == "periodic" else 0.0
        self.up = np.array([0.0, 1.0, 0.0]) if UsdGeom.GetStageUpAxis(self.stage) == "Y" else np.array([0.0, 0.0, 1.0])
        wall = self.stage.GetPrimAtPath("/World/Drum/WallSpheres")
        self.wall = UsdGeom.PointInstancer(wall) if wall and wall.IsA(UsdGeom.PointInstancer) else None
        meshes = self.stage.GetPrimAtPath("/World/Meshes")
        self.meshes = [UsdGeom.Mesh(prim) for prim in (Usd.PrimRange(meshes) if meshes else [])
                       if prim.IsA(UsdGeom.Mesh)]
        """The mesh walls (``UsdGeom.Mesh`` of triangles, posed by their parent's time-sampled transform)."""

    def grain_positions(self, frame: int) -> np.ndarray:
        """World positions (m, float64) of the grains at ``frame`` (through the prim's transform)."""
        from warpdem.io.usd import grain_world_positions

        if self.grains.GetPositionsAttr().Get(float(self.start + frame)) is None:
            raise SceneError(f"/World/Grains has no positions at frame {frame}", file=str(self.path))
        return grain_world_positions(self.grains, float(self.start + frame))

    def wall_spheres(self, frame: int) -> tuple[np.ndarray, np.ndarray]:
        if self.wall is None:
            return np.zeros((0, 3)), np.zeros(0)
        time = float(self.start + frame)
        local = np.asarray(self.wall.GetPositionsAttr().Get(time), dtype=np.float64)
        matrix = np.asarray(self.UsdGeom.Xformable(self.wall.GetPrim()).ComputeLocalToWorldTransform(time))
        world = local @ matrix[:3, :3] + matrix[3, :3]  # USD matrices act on row vectors
        scales = self.wall.GetScalesAttr().Get(time)
        radii = np.asarray(scales, dtype=np.float64)[:, 0] if scales is not None else np.full(len(local), 1.0)
        return world, radii * np.linalg.norm(matrix[0, :3])

    def mesh_triangles(self, frame: int) -> tuple[np.ndarray, np.ndarray]:
        """Every mesh wall's world vertices (V, 3, m) and triangles (T, 3) at ``frame``."""
        time = float(self.start + frame)
        vertices, triangles = [np.zeros((0, 3))], [np.zeros((0, 3), dtype=np.int64)]
        for mesh in self.meshes:
            local = np.asarray(mesh.GetPointsAttr().Get(time), dtype=np.float64).reshape(-1, 3)
            counts = np.asarray(mesh.GetFaceVertexCountsAttr().Get(), dtype=np.int64)
            if counts.size and np.any(counts != 3):
                raise SceneError(f"{mesh.GetPath()} has faces that are not triangles", file=str(self.path))
            matrix = np.asarray(self.UsdGeom.Xformable(mesh.GetPrim()).ComputeLocalToWorldTransform(time))
            triangles.append(np.asarray(mesh.GetFaceVertexIndicesAttr().Get(), np.int64).reshape(-1, 3)
                             + sum(len(v) for v in vertices))
            vertices.append(local @ matrix[:3, :3] + matrix[3, :3])
        return np.concatenate(vertices), np.concatenate(triangles)

    def speeds(self, frame: int) -> np.ndarray:
        """|dx/dt| of each grain from the neighbouring frame (m/s; the periodic jump removed)."""
        if self.frame_count < 2:
            return np.zeros(len(self.species))
        other = frame - 1 if frame > 0 else 1
        dx = self.grain_positions(frame) - self.grain_positions(other)
        if self.period > 0:
            along = dx @ self.axis
            dx -= np.outer(np.round(along / self.period) * self.period, self.axis)
        dt = abs(float(self.times[frame]) - float(self.times[other])) or 1.0
        return np.linalg.norm(dx, axis=1) / dt


def _json_list(value, default):
    import json

    if value is None:
        return default
    if isinstance(value, str):
        try:
            return json.loads(value)
        except ValueError:
            return default
    return list(value)


def id_colors(ids: np.ndarray) -> np.ndarray:
    """Distinct, stable colours from ids (golden-ratio hues)."""
    hues = (np.asarray(ids, dtype=np.float64) * 0.6180339887498949) % 1.0
    return np.array([colorsys.hsv_to_rgb(h, 0.65, 0.95) for h in hues])


def speed_colors(speed: np.ndarray, vmax: float) -> np.ndarray:
    import matplotlib

    return np.asarray(matplotlib.colormaps["viridis"](np.clip(speed / max(vmax, 1e-30), 0.0, 1.0)))[:, :3]


def make_frame(trajectory: Trajectory, frame: int, color_by: str, speed_max: float | None = None) -> tuple[Frame, dict]:
    grains = trajectory.grain_positions(frame)
    info = {}
    if color_by == "species":
        colors = np.asarray(trajectory.species_colors, dtype=np.float64)[trajectory.species]
    elif color_by == "id":
        colors = id_colors(trajectory.ids)
    else:
        speed = trajectory.speeds(frame)
        vmax = speed_max if speed_max is not None else float(np.percentile(speed, 99)) if speed.size else 1.0
        colors, info["speed_max"] = speed_colors(speed, vmax), vmax
    walls, wall_radii = trajectory.wall_spheres(frame)
    center = np.concatenate([grains, walls])
    radius = np.concatenate([trajectory.radii, wall_radii])
    color = np.concatenate([colors, np.tile(WALL_COLOR, (len(walls), 1))])
    mesh_vertices, mesh_triangles = trajectory.mesh_triangles(frame)
    return Frame(time=float(trajectory.times[frame]), center=center, radius=radius, color=color,
                 grains=len(grains), mesh_vertices=mesh_vertices, mesh_triangles=mesh_triangles), info


def parse_camera(text: str) -> str | np.ndarray:
    if text in CAMERAS:
        return text
    try:
        values = [float(v) for v in text.split(",")]
    except ValueError:
        values = []
    if len(values) != 3 or not all(math.isfinite(v) for v in values):
        raise SceneError(f"{text!r} is not allowed: use {', '.join(CAMERAS)} or a camera position x,y,z (m)",
                         key="--camera")
    return np.array(values)


def frame_camera(view, target: np.ndarray, extent: float, axis: np.ndarray, up: np.ndarray, width: int,
                 height: int) -> Camera:
    """A perspective camera looking at ``target`` that fits a sphere of radius ``extent``."""
    axis = axis / np.linalg.norm(axis)
    up_t = up - (up @ axis) * axis
    if np.linalg.norm(up_t) < 1e-9:
        up_t = np.cross(axis, [1.0, 0.0, 0.0])
    up_t /= np.linalg.norm(up_t)
    side = np.cross(up_t, axis)
    if isinstance(view, str):
        direction = {"axis": axis, "side": side, "iso": (axis + side + up_t) / math.sqrt(3.0)}[view]
        aspect = width / height
        half = math.tan(FIELD_OF_VIEW / 2.0) * min(1.0, aspect)
        distance = 1.08 * extent / math.sin(math.atan(half))
        eye = target + distance * direction
    else:
        eye = np.asarray(view, dtype=np.float64)
    forward = target - eye
    forward /= np.linalg.norm(forward)
    camera_up = up_t if isinstance(view, str) and view != "iso" else up
    right = np.cross(forward, camera_up)
    if np.linalg.norm(right) < 1e-9:
        right = np.cross(forward, side)
    right /= np.linalg.norm(right)
    true_up = np.cross(right, forward)
    half_height = math.tan(FIELD_OF_VIEW / 2.0)
    return Camera(eye=eye, forward=forward, right=right, up=true_up, half_width=half_height * width / height,
                  half_height=half_height)


def render_frame(frame: Frame, camera: Camera, width: int, height: int, device=None, shadows: bool = True,
                 ambient: float = 0.25) -> tuple[np.ndarray, np.ndarray]:
    """(H, W, 3) float image in 0..1 and (H, W) index of the sphere each pixel shows (-1: none)."""
    device = wp.get_device(device) if device is not None else wp.get_device("cpu")
    # The rays and the BVH are float32: the scene is cast relative to the camera, so that its
    # precision follows the view, not the distance from the origin.
    relative = frame.center - camera.eye
    with wp.ScopedDevice(device):
        center = wp.array(relative.astype(np.float32), dtype=wp.vec3)
        radius = wp.array(frame.radius.astype(np.float32), dtype=float)
        color = wp.array(frame.color.astype(np.float32), dtype=wp.vec3)
        extent = frame.radius[:, None]
        lowers = wp.array((relative - extent).astype(np.float32), dtype=wp.vec3)
        uppers = wp.array((relative + extent).astype(np.float32), dtype=wp.vec3)
        bvh = wp.Bvh(lowers, uppers)
        image = wp.zeros(width * height, dtype=wp.vec3)
        sphere = wp.zeros(width * height, dtype=wp.int32)
        light = -camera.forward + 0.55 * camera.up - 0.35 * camera.right
        light /= np.linalg.norm(light)
        has_mesh = len(frame.mesh_triangles) > 0
        points = frame.mesh_vertices - camera.eye if has_mesh else np.array([[0.0, 0.0, 0.0], [1e-6, 0, 0], [0, 1e-6, 0]])
        mesh = wp.Mesh(points=wp.array(points.astype(np.float32), dtype=wp.vec3),
                       indices=wp.array((frame.mesh_triangles if has_mesh else np.array([[0, 1, 2]])).reshape(-1)
                                        .astype(np.int32), dtype=wp.int32))
        wp.launch(render_spheres, width * height,
                  inputs=[bvh.id, center, radius, color, mesh.id, int(has_mesh), wp.vec3(*MESH_COLOR), wp.vec3(0.0), wp.vec3(*camera.forward),
                          wp.vec3(*camera.right), wp.vec3(*camera.up), camera.half_width, camera.half_height,
                          int(camera.orthographic), wp.vec3(*light), wp.vec3(*BACKGROUND), ambient, int(shadows),
                          width, height],
                  outputs=[image, sphere])
        pixels = image.numpy().reshape(height, width, 3)
        index = sphere.numpy().reshape(height, width)
    return pixels, index


def save_png(path, pixels: np.ndarray, legend=None, colorbar=None, title: str = "") -> None:
    """The picture at its own pixel size, with a species legend or a speed colour bar drawn on it."""
    import matplotlib
    from matplotlib.patches import Patch

    from warpdem.io.plots import pyplot, save_figure

    plt = pyplot()
    height, width = pixels.shape[:2]
    dpi = 100
    figure = plt.figure(figsize=(width / dpi, height / dpi), dpi=dpi)
    axes = figure.add_axes([0, 0, 1, 1])
    axes.imshow(np.clip(pixels, 0, 1), interpolation="nearest")
    axes.set_axis_off()
    scale = max(0.6, height / 720)
    if legend:
        axes.legend(handles=[Patch(facecolor=c, edgecolor="0.3", label=n) for n, c in legend], loc="upper right",
                    fontsize=9 * scale, framealpha=0.85)
    if colorbar is not None:
        bar = figure.add_axes([0.86, 0.15, 0.02, 0.7])
        norm = matplotlib.colors.Normalize(vmin=0.0, vmax=colorbar)
        figure.colorbar(matplotlib.cm.ScalarMappable(norm=norm, cmap="viridis"), cax=bar, label="speed (m/s)")
    if title:
        axes.text(0.01, 0.99, title, transform=axes.transAxes, va="top", ha="left", fontsize=9 * scale, color="0.2")
    save_figure(figure, path, dpi=dpi)


def parse_frames(text: str | None, count: int) -> list[int]:
    """"a:b:step" (Python slice syntax, b exclusive) over the trajectory's frames."""
    if not text:
        return list(range(count))
    parts = text.split(":")
    try:
        values = [int(p) if p.strip() else None for p in parts]
    except ValueError:
        values = []
    if not 1 <= len(values) <= 3:
        raise SceneError(f"{text!r} is not allowed: use a:b:step (e.g. 0:100:5) or one frame number", key="--frames")
    if len(values) == 1:
        if values[0] is None or not -count <= values[0] < count:
            raise SceneError(f"frame {text} does not exist: the trajectory has {count} frames", key="--frames")
        return [values[0] % count]
    frames = list(range(count))[slice(*values)]
    if not frames:
        raise SceneError(f"{text!r} selects no frame of the {count}", key="--frames")
    return frames


def render_trajectory(path, out_dir, frames: str | None = None, width: int = 1280, height: int = 720,
                      camera: str = "axis", color_by: str = "species", gif=None, device=None, shadows: bool = True,
                      progress=None) -> list[Path]:
    """Render frames of a USD trajectory into PNGs (and a GIF); returns the PNG paths."""
    from warpdem.engine.device import resolve_device
    from warpdem.scene import validate as schema

    color_by = schema.string(color_by, "--color-by", COLOR_MODES)
    if width < 16 or height < 16 or width > 16384 or height > 16384:
        raise SceneError(f"{width}x{height} is not allowed: 16 to 16384 pixels each way", key="--width/--height")
    view = parse_camera(camera)
    warp_device = resolve_device(device)
    trajectory = Trajectory(path)
    selected = parse_frames(frames, trajectory.frame_count)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    # One camera for the whole animation, framed on the first frame's spheres.
    first, _ = make_frame(trajectory, selected[0], "species")
    target = trajectory.drum_center if np.all(np.isfinite(trajectory.drum_center)) else \
        0.5 * (first.center.min(axis=0) + first.center.max(axis=0))
    extent = float(np.max(np.linalg.norm(first.center - target, axis=1) + first.radius))
    cam = frame_camera(view, target, extent, trajectory.axis, trajectory.up, width, height)
    speed_max = None
    if color_by == "speed":
        speed_max = max(float(np.percentile(trajectory.speeds(k), 99)) for k in selected) or 1.0
    written = []
    for n, k in enumerate(selected):
        frame, info = make_frame(trajectory, k, color_by, speed_max)
        pixels, _ = render_frame(frame, cam, width, height, warp_device, shadows=shadows)
        legend = list(zip(trajectory.species_names, trajectory.species_colors)) if color_by == "species" else None
        target_path = out_dir / f"frame_{k:05d}.png"
        save_png(target_path, pixels, legend=legend, colorbar=info.get("speed_max"), title=f"t = {frame.time:.3f} s")
        written.append(target_path)
        if progress:
            progress(n + 1, len(selected), target_path)
    if gif:
        save_gif(gif, written, fps=min(30.0, trajectory.stage.GetTimeCodesPerSecond() or 10.0))
    return written


def save_gif(path, pngs: list[Path], fps: float = 10.0) -> None:
    from PIL import Image

    images = [Image.open(p).convert("P", palette=Image.ADAPTIVE) for p in pngs]
    buffer = io.BytesIO()
    images[0].save(buffer, format="GIF", save_all=True, append_images=images[1:], duration=int(1000 / fps), loop=0)
    write_atomic(path, buffer.getvalue())
