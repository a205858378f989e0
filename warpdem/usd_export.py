"""Trajectories as USD (usd-core), for off-screen rendering and any USD viewer.

Layout of ``trajectory.usdc`` (SI units: metersPerUnit = 1; time codes are frame numbers at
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
import os
import tempfile
from pathlib import Path

import numpy as np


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


def write_trajectory(path, *, frame_times, positions, orientations, radii, ids, species_index, species_names,
                     species_colors, fps: float, gravity, parameters: dict, origin=(0.0, 0.0, 0.0),
                     wall_sphere_positions=None, wall_sphere_radii=None, wall_center_initial=None, wall_centers=None,
                     wall_rotations=None) -> None:
    """Write the frames atomically into ``path`` (.usdc or .usda).

    positions (F, N, 3) m relative to ``origin`` (m, float64: the Grains prim's translate),
    orientations (F, N, 4) as (x, y, z, w), radii (N,) m, species_index (N,); wall_centers (F, 3)
    and wall_rotations (F, 4, as x, y, z, w) give the drum's pose per frame.
    """
    Gf, Sdf, Usd, UsdGeom, Vt = _pxr()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    handle, temporary = tempfile.mkstemp(dir=path.parent, prefix=f".{path.stem}.", suffix=path.suffix)
    os.close(handle)
    os.unlink(temporary)  # USD creates the layer itself
    try:
        stage = Usd.Stage.CreateNew(temporary)
        UsdGeom.SetStageUpAxis(stage, up_axis(gravity))
        UsdGeom.SetStageMetersPerUnit(stage, 1.0)
        frames = len(frame_times)
        stage.SetTimeCodesPerSecond(float(fps))
        stage.SetFramesPerSecond(float(fps))
        stage.SetStartTimeCode(0.0)
        stage.SetEndTimeCode(float(max(frames - 1, 0)))
        world = UsdGeom.Xform.Define(stage, "/World")
        stage.SetDefaultPrim(world.GetPrim())
        layer = stage.GetRootLayer()
        layer.customLayerData = {"warpdem": _custom_data(parameters)}

        grains = UsdGeom.PointInstancer.Define(stage, "/World/Grains")
        grains.AddTranslateOp().Set(Gf.Vec3d(*map(float, origin)))
        prototypes = []
        for k, (name, color) in enumerate(zip(species_names, species_colors)):
            sphere = UsdGeom.Sphere.Define(stage, f"/World/Grains/Prototypes/species_{k}")
            sphere.CreateRadiusAttr(1.0)
            sphere.CreateExtentAttr([(-1.0, -1.0, -1.0), (1.0, 1.0, 1.0)])
            sphere.CreateDisplayColorAttr([Gf.Vec3f(*map(float, color))])
            sphere.GetPrim().SetCustomDataByKey("warpdem:species", str(name))
            prototypes.append(sphere.GetPath())
        grains.CreatePrototypesRel().SetTargets(prototypes)
        grains.CreateProtoIndicesAttr(Vt.IntArray([int(s) for s in species_index]))
        grains.CreateIdsAttr(Vt.Int64Array([int(i) for i in ids]))
        grains.CreateScalesAttr(Vt.Vec3fArray.FromNumpy(np.repeat(np.asarray(radii, np.float32)[:, None], 3, axis=1)))
        grains.GetPrim().CreateAttribute("warpdem:speciesNames", Sdf.ValueTypeNames.StringArray).Set(
            Vt.StringArray([str(n) for n in species_names]))
        grains.GetPrim().CreateAttribute("warpdem:frameTimes", Sdf.ValueTypeNames.DoubleArray).Set(
            Vt.DoubleArray([float(t) for t in frame_times]))
        position_attr = grains.CreatePositionsAttr()
        orientation_attr = grains.CreateOrientationsAttr()
        for k in range(frames):
            position_attr.Set(Vt.Vec3fArray.FromNumpy(np.ascontiguousarray(positions[k], dtype=np.float32)), float(k))
            q = np.asarray(orientations[k], dtype=np.float16)
            # quath is (real, imaginary): w first
            orientation_attr.Set(Vt.QuathArray.FromNumpy(np.ascontiguousarray(q[:, [3, 0, 1, 2]])), float(k))

        if wall_sphere_positions is not None and len(wall_sphere_positions):
            drum = UsdGeom.Xform.Define(stage, "/World/Drum")
            translate = drum.AddTranslateOp()
            orient = drum.AddOrientOp(UsdGeom.XformOp.PrecisionDouble)
            for k in range(frames):
                translate.Set(Gf.Vec3d(*map(float, wall_centers[k])), float(k))
                x, y, z, w = map(float, wall_rotations[k])
                orient.Set(Gf.Quatd(w, x, y, z), float(k))
            spheres = UsdGeom.PointInstancer.Define(stage, "/World/Drum/WallSpheres")
            prototype = UsdGeom.Sphere.Define(stage, "/World/Drum/WallSpheres/Prototypes/wall_sphere")
            prototype.CreateRadiusAttr(1.0)
            prototype.CreateExtentAttr([(-1.0, -1.0, -1.0), (1.0, 1.0, 1.0)])
            prototype.CreateDisplayColorAttr([Gf.Vec3f(0.6, 0.6, 0.65)])
            spheres.CreatePrototypesRel().SetTargets([prototype.GetPath()])
            local = np.asarray(wall_sphere_positions, np.float64) - np.asarray(wall_center_initial, np.float64)
            spheres.CreatePositionsAttr(Vt.Vec3fArray.FromNumpy(local.astype(np.float32)))
            spheres.CreateProtoIndicesAttr(Vt.IntArray([0] * len(local)))
            spheres.CreateScalesAttr(Vt.Vec3fArray.FromNumpy(
                np.repeat(np.asarray(wall_sphere_radii, np.float32)[:, None], 3, axis=1)))
        layer.Save()
        del stage
        os.chmod(temporary, 0o644)
        os.replace(temporary, path)
    finally:
        if os.path.exists(temporary):
            os.unlink(temporary)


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
