"""ParaView output: a .pvd collection of VTK XML PolyData (.vtp) files, one per frame and dataset.

    trajectory.pvd                 the collection: every frame's time and files, opened in one go
    vtk/grains_KKKKKK.vtp          points at the grain centres (float64, m) with point arrays
                                   radius (m), velocity (m/s), angular_velocity (rad/s), species,
                                   material, id, contacts (count at the frame's step)
    vtk/walls_KKKKKK.vtp           the planes as squares, the cylinders as tubes, the meshes' triangles at their pose
                                   (cell array ``wall``: the wall's index), where the scene has them
    vtk/wall_spheres_KKKKKK.vtp    the wall spheres' centres at their pose, with radius and wall
    vtk/grains_rankR_KKKKKK.vtp    a run over MPI ranks: each rank's own grains (``RankVtkSeries``)

Binary, LZ4-compressed (ParaView reads it since 5.5), written with the ``vtk`` package's XML
writer (``pip install warpdem[vtk]``; tools/vtk_benchmark.py measured it against its zlib
compression, meshio and pyevtk: docs/performance.md, "ParaView output").
Each file is written atomically and the .pvd rewritten after it, so a run killed at any moment
leaves a readable series of the frames before. In ParaView: File > Open trajectory.pvd, Apply;
on the grains block a Glyph filter (Glyph Type Sphere, Scale Array radius, Scale Factor 2, since
the unit sphere source has radius 0.5), coloured by any array.
"""

from __future__ import annotations

from pathlib import Path
from xml.sax.saxutils import quoteattr

import numpy as np

from warpdem.errors import SceneError
from warpdem.io.files import replace_atomically, write_atomic
from warpdem.scene.meshes import quaternion_rotate

PLANE_HALF_SIZE_FACTOR = 0.6
"""A plane is drawn as a square of half-size this times the scene's extent (it is infinite)."""
CYLINDER_SEGMENTS = 64
"""Facets around a cylinder's circumference."""


def _vtk():
    try:
        import vtk
        from vtk.util import numpy_support
    except ImportError:
        raise SceneError("writing ParaView files needs the vtk package: pip install 'warpdem[vtk]' (or pip install "
                         "vtk)", key="simulation.vtk") from None
    return vtk, numpy_support


class VtkSeriesFile:
    """The series of one run: ``append`` a frame, ``frames`` (time and files of each) to resume."""

    def __init__(self, path, model, frames=(), compressor: str = "lz4", clear_stale: bool = True):
        self.path = Path(path)
        self.compressor = compressor
        """"lz4" (default) or "zlib" (10 % smaller, 30 times slower to write: tools/vtk_benchmark.py)."""
        self.folder = self.path.parent / "vtk"
        self.folder.mkdir(parents=True, exist_ok=True)
        self.model = model
        self.frames: list[dict] = [dict(f) for f in frames]
        kept = {name for frame in self.frames for name in frame["files"]}
        for stale in self.folder.glob("*.vtp") if clear_stale else ():  # past the frames kept (a resume)
            if f"vtk/{stale.name}" not in kept:
                stale.unlink()
        position = model.initial["position"]
        extent = float(np.ptp(position, axis=0).max()) if len(position) else 1.0
        self.extent = max(extent, 2.0 * model.max_particle_radius if model.particle_count else 1.0)
        self.center = 0.5 * (position.min(axis=0) + position.max(axis=0)) if len(position) else np.zeros(3)

    def append(self, time: float, state: dict, contacts: np.ndarray, wall_poses, wall_sphere_positions) -> None:
        """One frame: ``state`` as ``Simulation.particle_state()`` (stable-id order), contact counts
        (N,), wall poses (centres (W, 3), rotations (W, 4)), wall-sphere world positions (S, 3)."""
        k = len(self.frames)
        files = [self._write(f"grains_{k:06d}.vtp", self._grains(state, contacts))]
        walls = self._walls(*wall_poses)
        if walls is not None:
            files.append(self._write(f"walls_{k:06d}.vtp", walls))
        if wall_sphere_positions is not None and len(wall_sphere_positions):
            files.append(self._write(f"wall_spheres_{k:06d}.vtp", self._wall_spheres(wall_sphere_positions)))
        self.frames.append(dict(time=float(time), files=files))
        self._write_collection()

    def _write(self, name: str, polydata) -> str:
        vtk, _ = _vtk()
        path = self.folder / name

        def write(temporary):
            writer = vtk.vtkXMLPolyDataWriter()
            writer.SetFileName(temporary)
            writer.SetInputData(polydata)
            writer.SetDataModeToAppended()
            writer.EncodeAppendedDataOff()  # raw binary
            if self.compressor == "zlib":
                writer.SetCompressorTypeToZLib()
            else:
                writer.SetCompressorTypeToLZ4()
            writer.SetHeaderTypeToUInt64()
            if not writer.Write():
                raise OSError(f"vtkXMLPolyDataWriter could not write {path}")

        replace_atomically(path, write)
        return f"vtk/{name}"

    @staticmethod
    def _points(positions: np.ndarray):
        vtk, numpy_support = _vtk()
        points = vtk.vtkPoints()
        points.SetData(numpy_support.numpy_to_vtk(np.ascontiguousarray(positions, dtype=np.float64), deep=True))
        return points

    @staticmethod
    def _vertices(count: int):
        """One vertex cell per point (ParaView shows points without glyphs, and Glyph takes them)."""
        vtk, numpy_support = _vtk()
        cells = vtk.vtkCellArray()
        offsets = numpy_support.numpy_to_vtkIdTypeArray(np.arange(count + 1, dtype=np.int64), deep=True)
        connectivity = numpy_support.numpy_to_vtkIdTypeArray(np.arange(count, dtype=np.int64), deep=True)
        cells.SetData(offsets, connectivity)
        return cells

    @staticmethod
    def _add_array(data, name: str, values: np.ndarray) -> None:
        _, numpy_support = _vtk()
        array = numpy_support.numpy_to_vtk(np.ascontiguousarray(values), deep=True)
        array.SetName(name)
        data.AddArray(array)

    def _grains(self, state: dict, contacts: np.ndarray):
        vtk, _ = _vtk()
        n = len(state["radius"])
        polydata = vtk.vtkPolyData()
        polydata.SetPoints(self._points(state["position"]))
        polydata.SetVerts(self._vertices(n))
        data = polydata.GetPointData()
        drum = self.model.drum
        species = drum.species_of(state, self.model.material_names, self.model.has_flows) if drum is not None \
            else state["material"]
        for name, values in (("radius", state["radius"]), ("velocity", state["velocity"]),
                             ("angular_velocity", state["angular_velocity"]), ("orientation", state["orientation"]),
                             ("species", np.asarray(species, np.int32)), ("material", state["material"]),
                             ("id", state["id"]), ("contacts", np.asarray(contacts, np.int32))):
            self._add_array(data, name, values)
        data.SetActiveScalars("radius")
        return polydata

    def _walls(self, centers: np.ndarray, rotations: np.ndarray):
        """Planes (squares), cylinders (tubes) and meshes (their triangles) at their poses, or None
        when the scene has none of them."""
        vtk, numpy_support = _vtk()
        points, polygons, owner = [], [], []
        half = PLANE_HALF_SIZE_FACTOR * self.extent
        for w, wall in enumerate(self.model.walls):
            if wall.kind == "spheres":
                continue
            q, c = rotations[w], centers[w]
            if wall.kind == "mesh":  # its triangles at its pose
                first = sum(len(p) for p in points)
                points.append(wall.posed_vertices(c, q))
                polygons.extend((wall.mesh.faces + first).tolist())
                owner.extend([w] * len(wall.mesh.faces))
                continue
            point = c + quaternion_rotate(q, np.asarray(wall.point, np.float64)
                                          - np.asarray(wall.rotation_center, np.float64))
            direction = quaternion_rotate(q, np.asarray(wall.direction, np.float64))
            a = np.cross(direction, [1.0, 0.0, 0.0] if abs(direction[0]) < 0.9 else [0.0, 1.0, 0.0])
            a /= np.linalg.norm(a)
            b = np.cross(direction, a)
            first = sum(len(p) for p in points)
            if wall.kind == "plane":
                middle = point + (self.center - point) - np.dot(self.center - point, direction) * direction
                corners = [middle + half * (sa * a + sb * b) for sa, sb in ((-1, -1), (1, -1), (1, 1), (-1, 1))]
                points.append(np.asarray(corners))
                polygons.append([first + i for i in range(4)])
                owner.append(w)
            else:
                along = np.dot(self.center - point, direction)
                angles = np.linspace(0.0, 2.0 * np.pi, CYLINDER_SEGMENTS, endpoint=False)
                ring = wall.radius * (np.cos(angles)[:, None] * a + np.sin(angles)[:, None] * b)
                ends = [point + (along + s * half) * direction for s in (-1.0, 1.0)]
                points.append(np.concatenate([ends[0] + ring, ends[1] + ring]))
                m = CYLINDER_SEGMENTS
                for i in range(m):
                    j = (i + 1) % m
                    polygons.append([first + i, first + j, first + m + j, first + m + i])
                    owner.append(w)
        if not polygons:
            return None
        polydata = vtk.vtkPolyData()
        polydata.SetPoints(self._points(np.concatenate(points)))
        cells = vtk.vtkCellArray()
        for polygon in polygons:
            cells.InsertNextCell(len(polygon), polygon)
        polydata.SetPolys(cells)
        self._add_array(polydata.GetCellData(), "wall", np.asarray(owner, np.int32))
        return polydata

    def _wall_spheres(self, positions: np.ndarray):
        vtk, _ = _vtk()
        model = self.model
        polydata = vtk.vtkPolyData()
        polydata.SetPoints(self._points(positions))
        polydata.SetVerts(self._vertices(len(positions)))
        data = polydata.GetPointData()
        self._add_array(data, "radius", model.wall_sphere_radius_host.astype(np.float32))
        self._add_array(data, "wall", model.wall_sphere_wall.numpy())
        data.SetActiveScalars("radius")
        return polydata

    def _write_collection(self) -> None:
        lines = ['<?xml version="1.0"?>', '<VTKFile type="Collection" version="1.0" byte_order="LittleEndian">',
                 "  <Collection>"]
        for frame in self.frames:
            for part, name in enumerate(frame["files"]):
                lines.append(f'    <DataSet timestep="{frame["time"]!r}" part="{part}" name={quoteattr(Path(name).stem.rsplit("_", 1)[0])} '
                             f"file={quoteattr(name)}/>")
        lines += ["  </Collection>", "</VTKFile>", ""]
        write_atomic(self.path, "\n".join(lines).encode())


class RankVtkSeries(VtkSeriesFile):
    """The series of a run over MPI ranks (``warpdem.run.ranks``), no grain gathered: every rank
    writes its own grains (vtk/grains_rankR_KKKKKK.vtp), rank 0 the walls and wall spheres (whole
    on every rank) and, once every rank has written its piece, the collection listing them all
    (a block a rank in ParaView; the same arrays as ``VtkSeriesFile``'s grains)."""

    def __init__(self, path, model, comm, center, extent: float, frames=()):
        self.comm = comm
        self.rank, self.ranks = comm.Get_rank(), comm.Get_size()
        if self.rank == 0:
            super().__init__(path, model, frames)  # (only rank 0 clears stale files: no race)
        if self.ranks > 1:
            self.comm.Barrier()
        if self.rank != 0:
            super().__init__(path, model, frames, clear_stale=False)
        self.center, self.extent = np.asarray(center, np.float64), float(extent)  # the whole scene's

    def append(self, time: float, state: dict, contacts: np.ndarray, wall_poses, wall_sphere_positions) -> None:
        """This rank's grains of one frame (``state``: its own grains by stable id) and, on rank
        0, the walls and the collection; every rank calls it together."""
        k = len(self.frames)
        self._write(f"grains_rank{self.rank}_{k:06d}.vtp", self._grains(state, contacts))
        files = [f"vtk/grains_rank{r}_{k:06d}.vtp" for r in range(self.ranks)]
        if self.rank == 0:
            walls = self._walls(*wall_poses)
            if walls is not None:
                files.append(self._write(f"walls_{k:06d}.vtp", walls))
            if wall_sphere_positions is not None and len(wall_sphere_positions):
                files.append(self._write(f"wall_spheres_{k:06d}.vtp", self._wall_spheres(wall_sphere_positions)))
        if self.ranks > 1:
            self.comm.Barrier()  # every piece on disk before the collection names it
        self.frames.append(dict(time=float(time), files=files))
        if self.rank == 0:
            self._write_collection()


def read_polydata(path) -> dict:
    """Points (float64) and every point/cell array of a .vtp file (tests, tools)."""
    vtk, numpy_support = _vtk()
    reader = vtk.vtkXMLPolyDataReader()
    reader.SetFileName(str(path))
    reader.Update()
    output = reader.GetOutput()
    out = dict(points=numpy_support.vtk_to_numpy(output.GetPoints().GetData()))
    for data in (output.GetPointData(), output.GetCellData()):
        for i in range(data.GetNumberOfArrays()):
            out[data.GetArrayName(i)] = numpy_support.vtk_to_numpy(data.GetArray(i))
    return out
