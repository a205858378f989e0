"""Trajectories as USD (usd-core), for off-screen rendering and any USD viewer.

Layout of ``trajectory.usdc`` (its time samples in value clips, one file per frame under
``trajectory.frames/``: ``TrajectoryFile``; SI units: metersPerUnit = 1; time codes are frame numbers at
``timeCodesPerSecond`` = fps: frames are 1/fps of simulated time apart, and the end of every
stage is a frame too; ``warpdem:frameTimes`` gives each frame's exact simulated time):

    /World                       Xform, default prim; customData: the scene's parameters
    /World/Grains                PointInstancer of the grains
        xformOp:translate        double3, the trajectory's origin o (m): the float64 centres x
                                 are written as x - o, so that float32 points keep them to
                                 6e-8 of the scene's size however far from 0 the scene sits
        prototypes               one unit Sphere per species under Grains/Prototypes, coloured
                                 with that species' displayColor (protoIndices = species)
        positions                point3f[], time-sampled, m, relative to the origin
        orientations             quath[], time-sampled (x, y, z, w of the state, as w + xyz)
        scales                   float3[] (radius, radius, radius), m
        ids                      int64[], the particles' stable ids
    /World/Drum                  Xform, time-sampled translate c(t) (double3) and orient q(t)
                                 (quatd) of the drum
    /World/Drum/WallSpheres      PointInstancer of the wall spheres in the drum's frame (x0 - c0)

The layer's customLayerData["warpdem"] holds the scene's parameters (drum size, speed, species,
dt, integrator, ...; flat keys, and all of it as JSON under "json"), and ``/World/Grains`` has ``warpdem:speciesNames`` and
``warpdem:frameTimes`` (the simulated time of each frame, s).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from warpdem.io.files import replace_atomically


def _pxr():
    try:
        from pxr import Gf, Sdf, Usd, UsdGeom, Vt
    except ImportError as error:  # pragma: no cover - usd-core is a dependency
        raise RuntimeError("writing USD needs usd-core (pip install usd-core)") from error
    return Gf, Sdf, Usd, UsdGeom, Vt


def up_axis(gravity) -> str:
    """"Y" when gravity points along -y, else "Z" (USD allows only these two)."""
    g = np.asarray(gravity, dtype=float)
    return "Y" if np.linalg.norm(g) > 0 and abs(g[1]) > max(abs(g[0]), abs(g[2])) else "Z"


def _plain(value):
    """JSON-able copy (numpy -> lists) for customData."""
    return json.loads(json.dumps(value, default=lambda v: v.tolist() if hasattr(v, "tolist") else str(v)))


def _custom_data(parameters: dict) -> dict:
    """Flat customData: numbers, strings and booleans as they are (dotted keys for nested tables),
    lists as JSON text (USD's crate format stores no lists of mixed values), plus the whole
    parameter set as JSON under "json"."""
    out = {}

    def walk(prefix, value):
        if isinstance(value, dict):
            for key, item in value.items():
                walk(f"{prefix}.{key}" if prefix else str(key), item)
        elif isinstance(value, (bool, int, float, str)):
            out[prefix] = value
        elif value is None:
            out[prefix] = "none"
        else:
            out[prefix] = json.dumps(value)

    plain = _plain(parameters)
    walk("", plain)
    out["json"] = json.dumps(plain)
    return out


class TrajectoryFile:
    """A USD trajectory written frame by frame: nothing but the current frame is held in memory.

    ``trajectory.usdc`` holds the stage's metadata, the scene's parameters, the frames' times and
    value clips; what does not change (prototypes, radii, ids, species, the wall spheres in the
    drum's frame) is written once into ``trajectory.frames/static.usdc``, its sublayer; frame k's
    time-varying values (grain positions and orientations, the drum's pose) live in
    ``trajectory.frames/frame_KKKKKK.usdc``. Each frame's file is written atomically, then the top
    layer (its clip list and ``warpdem:frameTimes``) is rewritten atomically: a run killed at any
    moment leaves every frame written before readable. ``reopen`` continues a trajectory after a
    resume, dropping frames a checkpoint did not reach; USD readers see one layer with time samples
    0 ... F-1 either way.
    """

    def __init__(self, path, *, radii, ids, species_index, species_names, species_colors, fps: float, gravity,
                 parameters: dict, origin=(0.0, 0.0, 0.0), wall_sphere_positions=None, wall_sphere_radii=None,
                 wall_center_initial=None, meshes=(), frames: int = 0, times=()):
        self.path = Path(path)
        self.meshes = list(meshes)
        """Mesh walls: dicts of ``points`` (V, 3, m, in the wall's frame: x0 - c0) and ``triangles``
        (T, 3), each a ``/World/Meshes/Mesh_K`` (its pose time-sampled, ``append``'s ``mesh_poses``)."""
        self.folder = self.path.with_name(self.path.stem + ".frames")
        self.folder.mkdir(parents=True, exist_ok=True)
        self.fps = float(fps)
        self.gravity, self.parameters, self.origin = gravity, parameters, np.asarray(origin, dtype=np.float64)
        self.static = dict(radii=np.asarray(radii), ids=np.asarray(ids), species_index=np.asarray(species_index),
                           species_names=list(species_names), species_colors=list(species_colors))
        self.has_drum = wall_sphere_positions is not None and len(wall_sphere_positions) > 0
        self.wall_sphere_positions, self.wall_sphere_radii = wall_sphere_positions, wall_sphere_radii
        self.wall_center_initial = wall_center_initial
        self.times = [float(t) for t in times][:frames]
        self._manifest = self.folder / "manifest.usda"
        self._static_layer = self.folder / "static.usdc"
        stale = [f for f in sorted(self.folder.glob("frame_*.usdc"))  # beyond the frames kept (a resume)
                 if not f.stem.split("_")[1].isdigit() or int(f.stem.split("_")[1]) >= len(self.times)]
        # The top layer must never name a frame file that is gone (a run killed in between would
        # leave it unreadable): a fresh trajectory removes an old top layer first, a resumed one
        # rewrites it with the frames it keeps first; then the frames past them go.
        if not self.times:
            self.path.unlink(missing_ok=True)
            self._manifest.unlink(missing_ok=True)  # (a fresh trajectory: its manifest comes from frame 0)
        if not self.times or not self._static_layer.exists():
            self._write_static()
        if self.times and stale:
            self._write_top()
        for path in stale:
            path.unlink()

    @property
    def frame_count(self) -> int:
        return len(self.times)

    def _frame_path(self, k: int) -> Path:
        return self.folder / f"frame_{k:06d}.usdc"

    def append(self, time: float, positions, orientations, wall_center=None, wall_rotation=None,
               mesh_poses=()) -> None:
        """One frame: positions (N, 3) m relative to the origin (float32), orientations (N, 4) as
        (x, y, z, w); the drum's centre (3,) and rotation (4, x y z w) when it has wall spheres;
        each mesh's (centre (3,), rotation (4, x y z w)) when there are meshes."""
        Gf, Sdf, Usd, UsdGeom, Vt = _pxr()
        k = len(self.times)
        code = float(k)
        final = self._frame_path(k)

        def write_frame(temporary):
            layer = Sdf.Layer.CreateNew(str(temporary))
            stage = Usd.Stage.Open(layer)
            grains = UsdGeom.PointInstancer.Define(stage, "/World/Grains")
            grains.CreatePositionsAttr().Set(
                Vt.Vec3fArray.FromNumpy(np.ascontiguousarray(positions, dtype=np.float32)), code)
            q = np.asarray(orientations, dtype=np.float16)
            # quath is (real, imaginary): w first
            grains.CreateOrientationsAttr().Set(Vt.QuathArray.FromNumpy(np.ascontiguousarray(q[:, [3, 0, 1, 2]])), code)
            if self.has_drum:
                drum = UsdGeom.Xform.Define(stage, "/World/Drum")
                drum.AddTranslateOp().Set(Gf.Vec3d(*map(float, wall_center)), code)
                x, y, z, w = map(float, wall_rotation)
                drum.AddOrientOp(UsdGeom.XformOp.PrecisionDouble).Set(Gf.Quatd(w, x, y, z), code)
            for k_mesh, (center, rotation) in enumerate(mesh_poses):
                mesh = UsdGeom.Xform.Define(stage, f"/World/Meshes/Mesh_{k_mesh}")
                mesh.AddTranslateOp().Set(Gf.Vec3d(*map(float, center)), code)
                x, y, z, w = map(float, rotation)
                mesh.AddOrientOp(UsdGeom.XformOp.PrecisionDouble).Set(Gf.Quatd(w, x, y, z), code)
            layer.Save()

        replace_atomically(final, write_frame, suffix=final.suffix)
        if not self._manifest.exists():
            manifest = Usd.ClipsAPI.GenerateClipManifestFromLayers([Sdf.Layer.FindOrOpen(str(final))], "/World")
            replace_atomically(self._manifest, lambda temporary: manifest.Export(str(temporary)),
                               suffix=self._manifest.suffix)
        self.times.append(float(time))
        self._write_top()

    def _write_static(self) -> None:
        """What never changes (prototypes, radii, ids, species, the wall spheres in the drum's
        frame), once, into ``trajectory.frames/static.usdc``, which the top layer sublayers."""
        Gf, Sdf, Usd, UsdGeom, Vt = _pxr()
        s = self.static

        def write_static(temporary):
            layer = Sdf.Layer.CreateNew(str(temporary))
            stage = Usd.Stage.Open(layer)
            UsdGeom.Xform.Define(stage, "/World")
            grains = UsdGeom.PointInstancer.Define(stage, "/World/Grains")
            grains.AddTranslateOp().Set(Gf.Vec3d(*map(float, self.origin)))
            prototypes = []
            for k, (name, color) in enumerate(zip(s["species_names"], s["species_colors"])):
                sphere = UsdGeom.Sphere.Define(stage, f"/World/Grains/Prototypes/species_{k}")
                sphere.CreateRadiusAttr(1.0)
                sphere.CreateExtentAttr([(-1.0, -1.0, -1.0), (1.0, 1.0, 1.0)])
                sphere.CreateDisplayColorAttr([Gf.Vec3f(*map(float, color))])
                sphere.GetPrim().SetCustomDataByKey("warpdem:species", str(name))
                prototypes.append(sphere.GetPath())
            grains.CreatePrototypesRel().SetTargets(prototypes)
            grains.CreateProtoIndicesAttr(Vt.IntArray.FromNumpy(np.asarray(s["species_index"], np.int32)))
            grains.CreateIdsAttr(Vt.Int64Array.FromNumpy(np.asarray(s["ids"], np.int64)))
            radii = np.asarray(s["radii"], np.float32)
            grains.CreateScalesAttr(Vt.Vec3fArray.FromNumpy(np.repeat(radii[:, None], 3, axis=1)))
            grains.GetPrim().CreateAttribute("warpdem:speciesNames", Sdf.ValueTypeNames.StringArray).Set(
                Vt.StringArray([str(n) for n in s["species_names"]]))
            grains.CreatePositionsAttr()
            grains.CreateOrientationsAttr()
            if self.has_drum:
                drum = UsdGeom.Xform.Define(stage, "/World/Drum")
                drum.AddTranslateOp()
                drum.AddOrientOp(UsdGeom.XformOp.PrecisionDouble)
                spheres = UsdGeom.PointInstancer.Define(stage, "/World/Drum/WallSpheres")
                prototype = UsdGeom.Sphere.Define(stage, "/World/Drum/WallSpheres/Prototypes/wall_sphere")
                prototype.CreateRadiusAttr(1.0)
                prototype.CreateExtentAttr([(-1.0, -1.0, -1.0), (1.0, 1.0, 1.0)])
                prototype.CreateDisplayColorAttr([Gf.Vec3f(0.6, 0.6, 0.65)])
                spheres.CreatePrototypesRel().SetTargets([prototype.GetPath()])
                local = np.asarray(self.wall_sphere_positions, np.float64) - np.asarray(self.wall_center_initial,
                                                                                         np.float64)
                spheres.CreatePositionsAttr(Vt.Vec3fArray.FromNumpy(local.astype(np.float32)))
                spheres.CreateProtoIndicesAttr(Vt.IntArray.FromNumpy(np.zeros(len(local), np.int32)))
                spheres.CreateScalesAttr(Vt.Vec3fArray.FromNumpy(
                    np.repeat(np.asarray(self.wall_sphere_radii, np.float32)[:, None], 3, axis=1)))
            if self.meshes:
                UsdGeom.Scope.Define(stage, "/World/Meshes")
            for k_mesh, mesh in enumerate(self.meshes):
                frame = UsdGeom.Xform.Define(stage, f"/World/Meshes/Mesh_{k_mesh}")
                frame.AddTranslateOp()
                frame.AddOrientOp(UsdGeom.XformOp.PrecisionDouble)
                frame.GetPrim().SetCustomDataByKey("warpdem:label", str(mesh.get("label", "")))
                surface = UsdGeom.Mesh.Define(stage, f"/World/Meshes/Mesh_{k_mesh}/Surface")
                points = np.asarray(mesh["points"], np.float32)
                triangles = np.asarray(mesh["triangles"], np.int32)
                surface.CreatePointsAttr(Vt.Vec3fArray.FromNumpy(points))
                surface.CreateFaceVertexCountsAttr(Vt.IntArray.FromNumpy(np.full(len(triangles), 3, np.int32)))
                surface.CreateFaceVertexIndicesAttr(Vt.IntArray.FromNumpy(triangles.reshape(-1)))
                surface.CreateExtentAttr([Gf.Vec3f(*map(float, points.min(axis=0))),
                                          Gf.Vec3f(*map(float, points.max(axis=0)))])
                surface.CreateSubdivisionSchemeAttr("none")
                surface.CreateDisplayColorAttr([Gf.Vec3f(0.55, 0.57, 0.62)])
            layer.Save()

        replace_atomically(self._static_layer, write_static, suffix=self._static_layer.suffix)

    def _write_top(self) -> None:
        """The small layer a reader opens: stage metadata, the static layer as a sublayer, the
        frames' clip list and times (rewritten after every frame; O(frames), not O(grains))."""
        Gf, Sdf, Usd, UsdGeom, Vt = _pxr()
        frames = len(self.times)

        def write_top(temporary):
            stage = Usd.Stage.CreateNew(str(temporary))
            root = stage.GetRootLayer()
            root.subLayerPaths.append(f"./{self.folder.name}/{self._static_layer.name}")
            UsdGeom.SetStageUpAxis(stage, up_axis(self.gravity))
            UsdGeom.SetStageMetersPerUnit(stage, 1.0)
            stage.SetTimeCodesPerSecond(self.fps)
            stage.SetFramesPerSecond(self.fps)
            stage.SetStartTimeCode(0.0)
            stage.SetEndTimeCode(float(max(frames - 1, 0)))
            world = UsdGeom.Xform.Define(stage, "/World")
            stage.SetDefaultPrim(world.GetPrim())
            root.customLayerData = {"warpdem": _custom_data(self.parameters)}
            grains = stage.OverridePrim("/World/Grains")
            grains.CreateAttribute("warpdem:frameTimes", Sdf.ValueTypeNames.DoubleArray).Set(
                Vt.DoubleArray(self.times))
            if frames:
                clips = Usd.ClipsAPI(world.GetPrim())
                relative = f"./{self.folder.name}/"
                clips.SetClipAssetPaths([Sdf.AssetPath(relative + self._frame_path(k).name) for k in range(frames)])
                clips.SetClipPrimPath("/World")
                clips.SetClipManifestAssetPath(Sdf.AssetPath(relative + self._manifest.name))
                clips.SetClipActive([(float(k), float(k)) for k in range(frames)])
                clips.SetClipTimes([(float(k), float(k)) for k in range(frames)])
            root.Save()

        replace_atomically(self.path, write_top, suffix=self.path.suffix)


def write_trajectory(path, *, frame_times, positions, orientations, radii, ids, species_index, species_names,
                     species_colors, fps: float, gravity, parameters: dict, origin=(0.0, 0.0, 0.0),
                     wall_sphere_positions=None, wall_sphere_radii=None, wall_center_initial=None, wall_centers=None,
                     wall_rotations=None) -> None:
    """Frames already in memory (tests, tools) through :class:`TrajectoryFile`: positions (F, N, 3)
    m relative to ``origin``, orientations (F, N, 4) as (x, y, z, w); wall_centers (F, 3) and
    wall_rotations (F, 4) the drum's pose per frame."""
    out = TrajectoryFile(path, radii=radii, ids=ids, species_index=species_index, species_names=species_names,
                         species_colors=species_colors, fps=fps, gravity=gravity, parameters=parameters,
                         origin=origin, wall_sphere_positions=wall_sphere_positions,
                         wall_sphere_radii=wall_sphere_radii, wall_center_initial=wall_center_initial)
    for k, time in enumerate(frame_times):
        out.append(time, positions[k], orientations[k], None if wall_centers is None else wall_centers[k],
                   None if wall_rotations is None else wall_rotations[k])


def grain_world_positions(instancer, time: float) -> np.ndarray:
    """A PointInstancer's positions at ``time`` in world coordinates (m, float64): its points
    through its prim's local-to-world transform (warpdem's: the origin's translate)."""
    from pxr import UsdGeom

    local = np.asarray(instancer.GetPositionsAttr().Get(time), dtype=np.float64).reshape(-1, 3)
    matrix = np.asarray(UsdGeom.Xformable(instancer.GetPrim()).ComputeLocalToWorldTransform(time), dtype=np.float64)
    return local @ matrix[:3, :3] + matrix[3, :3]  # USD matrices act on row vectors


def validate(path) -> list[str]:
    """Errors (as text) that usd-core's validators (those ``usdchecker`` runs) find in ``path``."""
    from pxr import Usd, UsdValidation

    stage = Usd.Stage.Open(str(path))
    registry = UsdValidation.ValidationRegistry()
    context = UsdValidation.ValidationContext(registry.GetOrLoadAllValidators())
    errors = context.Validate(stage)
    return [f"{e.GetValidator().GetMetadata().name if e.GetValidator() else '?'}: {e.GetMessage()}"
            for e in errors if e.GetType() == UsdValidation.ValidationErrorType.Error]


def read_frames(path) -> dict:
    """Grain positions (F, N, 3; world, m, float64), frame times (F,) and species indices from a
    trajectory."""
    from pxr import Usd, UsdGeom

    stage = Usd.Stage.Open(str(path))
    grains = UsdGeom.PointInstancer(stage.GetPrimAtPath("/World/Grains"))
    start, end = int(stage.GetStartTimeCode()), int(stage.GetEndTimeCode())
    positions = np.stack([grain_world_positions(grains, float(k)) for k in range(start, end + 1)])
    times = np.asarray(grains.GetPrim().GetAttribute("warpdem:frameTimes").Get())
    return dict(positions=positions, times=times, species=np.asarray(grains.GetProtoIndicesAttr().Get()),
                fps=stage.GetTimeCodesPerSecond())
