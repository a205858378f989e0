"""Domain decomposition: which process owns a grain, which grains it holds as ghosts.

A distributed run (``mpiexec -n N``) splits the domain into slabs along one axis, the drum's
axis by default: every slab then holds whole cross-sections, so a bed lying in the lower half
of the drum loads every slab alike, and the axial loads that do change (segregation, a kiln's
bed depth along its length) are what the load balancer moves the cuts for. Rank r owns the
grains whose centres lie in [edges[r], edges[r+1]) along the axis (the first and last slabs
extend to -inf and +inf on a closed axis; a periodic axis wraps) and holds as *ghosts* copies
of the other ranks' grains within ``reach`` (2 R_max + the halos' skin) of its slab's faces, so
that every contact of an owned grain is found on its rank (``SlabDecomposition``). A slab is at
least ``reach`` thick, so ghosts come from the two adjacent slabs only.

Where slabs would get thinner than a few reaches (a short drum on many ranks: the two halos of
a slab T thick copy 2 reach / T of its grains at every step), the slabs are cut again across
the axis, at right angles to it and to gravity (from wall to wall of a drum's bed), into a grid
of boxes (``GridDecomposition``, the grid chosen by ``choose_grid``): a box's ghosts are the
grains within ``reach`` of it along both directions, from the up to 8 boxes around it, its
corners included. Each direction's cuts are placed and moved alone (at the quantiles of the
load along it), so the boxes stay a grid and a grain moves to one of the boxes around its own.

How the engine (``warpdem.engine.distributed``) uses it: the owners send their ghosts' state
after every prediction (``halo_rows`` says which rows go to which rank, ``warpdem.engine.halo``
packs them); a pair across a face is computed on both ranks from bitwise the same inputs and its
spring lives with the lower stable id on both; between checks of the grains' moves along the
cut directions, grains that crossed a face migrate with their Gear rows and springs and the
ghost sets are made anew; every so often the cuts move to even out the load (grains and their
contacts).

This module is host code (NumPy, float64): it decides, the engine moves the rows.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from warpdem.errors import SceneError

CONTACT_WEIGHT = 1.0
"""A contact's load relative to a grain's in ``balanced``: the contact stage costs about as much
per contact as the integrator and the list per grain (docs/performance.md, the step profile)."""


class LoadByOwner:
    """The load queries of a decomposition with ``owner(positions)`` and ``ranks``."""

    def load(self, positions: np.ndarray, contacts: np.ndarray | None = None) -> np.ndarray:
        """Each rank's load, (ranks,) float64: its grains plus ``CONTACT_WEIGHT`` times their contacts."""
        weights = np.ones(len(positions))
        if contacts is not None:
            weights = weights + CONTACT_WEIGHT * np.asarray(contacts, dtype=np.float64)
        return np.bincount(self.owner(positions), weights=weights, minlength=self.ranks)

    def imbalance(self, positions: np.ndarray, contacts: np.ndarray | None = None) -> float:
        """The largest rank's load over the mean (1: even; the step waits for the largest)."""
        load = self.load(positions, contacts)
        return float(load.max() / load.mean()) if load.sum() > 0 else 1.0


@dataclass(frozen=True)
class SlabDecomposition(LoadByOwner):
    """N slabs along ``axis``: rank r owns ``edges[r] <= (x - origin) . axis < edges[r + 1]``."""

    axis: np.ndarray
    """Unit cut direction, (3,) float64."""
    origin: np.ndarray
    """Point from which positions along the axis are measured, m, (3,) float64."""
    edges: np.ndarray
    """Slab boundaries along the axis, m, (N + 1,) float64, increasing; on a periodic axis
    edges[N] - edges[0] is the period, otherwise edges[0] and edges[N] only bound the cuts
    (the end slabs own everything beyond them)."""
    reach: float
    """Distance within which a grain is a ghost of the neighbouring slab, m (the list reach,
    2 R_max + skin)."""
    periodic: bool
    """Whether the axis wraps (edges[0] and edges[N] are the same plane)."""

    @property
    def ranks(self) -> int:
        return len(self.edges) - 1

    @property
    def length(self) -> float:
        return float(self.edges[-1] - self.edges[0])

    # ------------------------------------------------------------------ construction

    @classmethod
    def uniform(cls, ranks: int, axis, low: float, high: float, reach: float, periodic: bool = False,
                origin=(0.0, 0.0, 0.0)) -> "SlabDecomposition":
        """Equal slabs between ``low`` and ``high`` (m along the axis from ``origin``)."""
        edges = np.linspace(float(low), float(high), int(ranks) + 1)
        return cls._checked(ranks, axis, origin, edges, reach, periodic)

    @classmethod
    def balanced(cls, ranks: int, axis, low: float, high: float, reach: float, positions: np.ndarray,
                 contacts: np.ndarray | None = None, periodic: bool = False,
                 origin=(0.0, 0.0, 0.0)) -> "SlabDecomposition":
        """Cuts at the weighted quantiles of the grains' positions along the axis (weight 1 a
        grain plus ``CONTACT_WEIGHT`` a contact), each slab at least ``reach`` thick."""
        check = cls.uniform(ranks, axis, low, high, reach, periodic, origin)  # validates the inputs
        along = check.along(positions)
        if periodic:
            along = check.edges[0] + np.mod(along - check.edges[0], check.length)
        weights = np.ones(len(along))
        if contacts is not None:
            weights = weights + CONTACT_WEIGHT * np.asarray(contacts, dtype=np.float64)
        edges = check.edges.copy()
        if len(along) and ranks > 1:
            order = np.argsort(along, kind="stable")
            cumulative = np.cumsum(weights[order])
            targets = cumulative[-1] * np.arange(1, ranks) / ranks
            picks = np.minimum(np.searchsorted(cumulative, targets), len(along) - 1)
            # halfway to the next grain along the axis: the grain at the quantile stays below
            # the cut (grains of a lattice, at one position across a whole layer, stay together)
            ordered = along[order]
            edges[1:-1] = 0.5 * (ordered[picks] + ordered[np.minimum(picks + 1, len(along) - 1)])
        edges = _spread(edges, reach)
        return cls._checked(ranks, axis, origin, edges, reach, periodic)

    @classmethod
    def _checked(cls, ranks, axis, origin, edges, reach, periodic) -> "SlabDecomposition":
        ranks = int(ranks)
        if ranks < 1:
            raise SceneError(f"ranks must be >= 1, got {ranks}", key="ranks")
        axis = np.asarray(axis, dtype=np.float64)
        norm = float(np.linalg.norm(axis))
        if axis.shape != (3,) or not norm > 0.0:
            raise SceneError(f"the decomposition axis must be a non-zero 3-vector, got {axis.tolist()}",
                             key="decomposition.axis")
        reach = float(reach)
        if not reach > 0.0:
            raise SceneError(f"the halo reach must be > 0 m, got {reach!r}", key="decomposition.reach")
        length = float(edges[-1] - edges[0])
        if ranks > 1 and length < ranks * reach * (1.0 - 1e-12):
            most = max(1, int(length / reach))
            raise SceneError(f"{ranks} ranks need slabs at least {reach:.4g} m thick (the halo reach, 2 R_max + "
                             f"skin) along the decomposition axis, whose extent is {length:.4g} m: at most {most} "
                             f"rank{'s' if most > 1 else ''}", key="ranks")
        return cls(axis=axis / norm, origin=np.asarray(origin, dtype=np.float64), edges=np.asarray(edges, float),
                   reach=reach, periodic=bool(periodic))

    # ------------------------------------------------------------------ queries

    def along(self, positions: np.ndarray) -> np.ndarray:
        """Position along the axis, m, (N,) float64."""
        return (np.asarray(positions, dtype=np.float64) - self.origin) @ self.axis

    def wrapped(self, positions: np.ndarray) -> np.ndarray:
        """``along`` brought into [edges[0], edges[N]) on a periodic axis."""
        along = self.along(positions)
        if self.periodic:
            along = self.edges[0] + np.mod(along - self.edges[0], self.length)
            along = np.where(along >= self.edges[-1], self.edges[0], along)  # mod's round-up at the period
        return along

    def owner(self, positions: np.ndarray) -> np.ndarray:
        """The rank owning each grain, (N,) int32: every grain exactly one."""
        along = self.wrapped(positions)
        rank = np.searchsorted(self.edges[1:-1], along, side="right")
        return rank.astype(np.int32)

    def neighbours(self, rank: int) -> list[int]:
        """The ranks whose slabs touch ``rank``'s (sorted; one on a periodic axis of two ranks,
        none with one rank)."""
        return sorted({(rank - 1) % self.ranks, (rank + 1) % self.ranks} - {rank})

    def halo_rows(self, rank: int, positions: np.ndarray) -> list[tuple[int, np.ndarray, float]]:
        """The ghosts ``rank`` needs: a list of (source rank, row indices into ``positions``,
        shift along the axis in m to add to their centres), one entry per face the rows come
        across (two entries from the same rank on a periodic axis of two ranks). Rows are sorted;
        a grain owned by ``rank`` itself is never its own ghost but across a periodic face with
        one rank, where it is its own image."""
        owners = self.owner(positions)
        along = self.wrapped(positions)
        low, high = self.edges[rank], self.edges[rank + 1]
        out = []
        for face in ("low", "high"):
            if face == "low":
                if rank == 0 and not self.periodic:
                    continue
                source = (rank - 1) % self.ranks
                shift = -self.length if rank == 0 else 0.0
                near = (owners == source) & (along + shift >= low - self.reach) & (along + shift < low)
            else:
                if rank == self.ranks - 1 and not self.periodic:
                    continue
                source = (rank + 1) % self.ranks
                shift = self.length if rank == self.ranks - 1 else 0.0
                near = (owners == source) & (along + shift < high + self.reach) & (along + shift >= high)
            rows = np.flatnonzero(near)
            if len(rows) or self.ranks > 1:
                out.append((int(source), rows, float(shift)))
        return out

    def histogram(self, positions: np.ndarray, weights: np.ndarray, bins: int) -> np.ndarray:
        """The weights of grains summed in ``bins`` equal bins between edges[0] and edges[N]
        along the axis, (bins,) float64 (a closed axis's grains beyond the outer edges in the
        end bins): what the ranks add up to place the cuts (``rebalanced``) without gathering
        any grain."""
        along = np.clip(self.wrapped(positions), self.edges[0], np.nextafter(self.edges[-1], -np.inf))
        return np.histogram(along, bins=int(bins), range=(self.edges[0], self.edges[-1]),
                            weights=np.asarray(weights, dtype=np.float64))[0]

    def rebalanced(self, histogram: np.ndarray) -> "SlabDecomposition":
        """New cuts at the quantiles of a ``histogram`` of the load (``histogram``'s bins, summed
        over every rank), each moved no further than its neighbouring cuts were (so that a grain
        goes at most to a neighbouring rank) and spread to the reach; the outer edges stay."""
        histogram = np.asarray(histogram, dtype=np.float64)
        total = float(histogram.sum())
        if self.ranks == 1 or not total > 0.0:
            return self
        bounds = np.linspace(self.edges[0], self.edges[-1], len(histogram) + 1)
        cumulative = np.concatenate([[0.0], np.cumsum(histogram)])
        targets = total * np.arange(1, self.ranks) / self.ranks
        cuts = np.interp(targets, cumulative, bounds)  # (linear within a bin; flat runs: their first bound)
        edges = self.edges.copy()
        edges[1:-1] = np.clip(cuts, self.edges[:-2], self.edges[2:])
        edges = _spread(edges, self.reach)
        if np.any(edges[1:-1] < self.edges[:-2]) or np.any(edges[1:-1] > self.edges[2:]):
            return self  # (the reach would push a cut past a neighbour's old one: keep these)
        return SlabDecomposition._checked(self.ranks, self.axis, self.origin, edges, self.reach, self.periodic)

    def describe(self) -> dict:
        """A JSON-ready summary (summary.json): the axis, the cuts, the reach."""
        return dict(ranks=self.ranks, axis=self.axis.tolist(), origin=self.origin.tolist(), edges=self.edges.tolist(),
                    reach=self.reach, periodic=self.periodic)


@dataclass(frozen=True)
class GridDecomposition(LoadByOwner):
    """Boxes cut along one or two directions: the slabs of ``cuts[0]`` (the drum's axis), each
    cut again by ``cuts[1]`` across it where slabs alone would get too thin (``choose_grid``).
    Rank ``i * n_1 + j`` owns the box of slab i along the first direction and slab j along the
    second; a grain is a ghost of every box (but its owner's) within ``reach`` of it along both
    directions, so the ghosts of a box come from the up to 8 boxes around it (its corners
    included). Every direction listed is cut at least twice but for a run of one rank."""

    cuts: tuple
    """One ``SlabDecomposition`` per cut direction (1 or 2), the same reach; their axes at
    right angles."""

    @classmethod
    def slabs(cls, decomposition: SlabDecomposition) -> "GridDecomposition":
        return cls((decomposition,))

    @property
    def shape(self) -> tuple:
        """Boxes along each cut direction."""
        return tuple(c.ranks for c in self.cuts)

    @property
    def ranks(self) -> int:
        return int(np.prod(self.shape))

    @property
    def reach(self) -> float:
        return self.cuts[0].reach

    @property
    def axes(self) -> list:
        """The unit cut directions, (3,) float64 each."""
        return [c.axis for c in self.cuts]

    def index(self, rank: int) -> tuple:
        """The box of ``rank``: its slab along each direction."""
        return tuple(int(i) for i in np.unravel_index(int(rank), self.shape))

    def owner(self, positions: np.ndarray) -> np.ndarray:
        """The rank owning each grain, (N,) int32: every grain exactly one."""
        slabs = [c.owner(positions) for c in self.cuts]
        return np.ravel_multi_index(slabs, self.shape).astype(np.int32) if len(positions) else \
            np.zeros(0, np.int32)

    def neighbours(self, rank: int) -> list[int]:
        """The ranks whose boxes touch ``rank``'s, across a face, an edge or a corner (sorted;
        across a periodic direction's wrap too)."""
        index = self.index(rank)
        found = set()
        for offsets in np.ndindex(*(3,) * len(self.cuts)):
            other = []
            for k, cut in enumerate(self.cuts):
                i = index[k] + offsets[k] - 1
                if cut.periodic:
                    i %= cut.ranks
                elif not 0 <= i < cut.ranks:
                    break
                other.append(i)
            else:
                found.add(int(np.ravel_multi_index(other, self.shape)))
        return sorted(found - {int(rank)})

    def halo_rows(self, rank: int, positions: np.ndarray) -> list[tuple[int, np.ndarray, np.ndarray]]:
        """The ghosts ``rank`` needs: (source rank, row indices into ``positions``, the shift in
        m, (3,), to add to their centres), one entry per source and periodic image they come
        from; rows sorted. A grain is a ghost where it (or its image across a periodic wrap)
        lies within ``reach`` of the box along every cut direction and another rank owns it, or
        it is the rank's own image (one rank along a periodic direction)."""
        owners = self.owner(positions)
        index = self.index(rank)
        near_by_shift = []  # per direction: [(shift index m, rows near the box at along + m L)]
        for k, cut in enumerate(self.cuts):
            along = cut.wrapped(positions)
            i = index[k]
            low = cut.edges[i] if (i > 0 or cut.periodic) else -np.inf
            high = cut.edges[i + 1] if (i < cut.ranks - 1 or cut.periodic) else np.inf
            images = (-1, 0, 1) if cut.periodic else (0,)
            near_by_shift.append([(m, (along + m * cut.length >= low - cut.reach)
                                   & (along + m * cut.length < high + cut.reach)) for m in images])
        out = []
        for combination in np.ndindex(*(len(n) for n in near_by_shift)):
            near = np.ones(len(positions), dtype=bool)
            shift = np.zeros(3)
            for k, pick in enumerate(combination):
                m, mask = near_by_shift[k][pick]
                near &= mask
                shift = shift + m * self.cuts[k].length * self.cuts[k].axis
            image = any(near_by_shift[k][pick][0] != 0 for k, pick in enumerate(combination))
            for source in np.unique(owners[near]).tolist():
                if source == rank and not image:
                    continue
                out.append((int(source), np.flatnonzero(near & (owners == source)), shift))
        out.sort(key=lambda entry: (entry[0], tuple(entry[2])))
        return out

    def histograms(self, positions: np.ndarray, weights: np.ndarray, bins: int) -> list[np.ndarray]:
        """``SlabDecomposition.histogram`` along each cut direction: what the ranks add up to
        move the cuts (``rebalanced``)."""
        return [c.histogram(positions, weights, bins) for c in self.cuts]

    def rebalanced(self, histograms: list) -> "GridDecomposition":
        """The cuts of each direction moved to the quantiles of its summed histogram (each no
        further than its neighbouring cuts: a grain moves to a neighbouring box at most)."""
        moved = tuple(c.rebalanced(h) for c, h in zip(self.cuts, histograms))
        return self if all(a is b for a, b in zip(moved, self.cuts)) else GridDecomposition(moved)

    def same_cuts(self, other: "GridDecomposition") -> bool:
        return all(np.array_equal(a.edges, b.edges) for a, b in zip(self.cuts, other.cuts))

    def describe(self) -> dict:
        """A JSON-ready summary (summary.json): the boxes along each direction, each direction's
        axis, cuts and periodicity, the reach."""
        return dict(ranks=self.ranks, shape=list(self.shape), reach=self.reach,
                    cuts=[dict(axis=c.axis.tolist(), edges=c.edges.tolist(), periodic=c.periodic)
                          for c in self.cuts])

    def text(self) -> str:
        """One line for the log: the cuts of each direction."""
        return "; ".join(f"{c.ranks} along {np.round(c.axis, 6).tolist()} cut at {np.round(c.edges[1:-1], 6).tolist()} m"
                         for c in self.cuts)


MAX_SLAB_GHOSTS = 0.1
"""``choose_grid``: slabs along the first direction alone while their halos copy at most this
share of a slab's grains (faces x reach / T: a slab T thick between two neighbours, 2 reach /
T); past it, the grid that copies the fewest. Measured (docs/performance.md, "A second cut
direction"): 2 slabs with 25 % ghosts ran 1.43x one process on 16 cores where 8 boxes across
ran 7.3x; a cut across a turning drum costs rebuilds instead (its bed crosses it), so slabs
keep a margin."""


def choose_grid(ranks: int, extents: list, reach: float, grid="auto") -> tuple:
    """Boxes along each direction (n_1, n_2), n_1 n_2 = ``ranks``, for ``extents`` [(length m,
    periodic), ...] of the first (cut) direction and the second (across). ``grid``: "auto"
    (slabs along the first while their ghosts are at most ``MAX_SLAB_GHOSTS`` of their grains,
    otherwise the grid whose boxes copy the fewest: the sum over the cut directions of faces x
    reach / thickness),
    "slabs" (the first direction only), or (n_1, n_2). Every cut box must be a reach thick."""
    ranks = int(ranks)
    lengths = [float(length) for length, _ in extents]
    periodic = [bool(p) for _, p in extents]
    most = [slab_count_limit(length, reach) for length in lengths]

    def fits(shape):
        return all(n == 1 or n <= m for n, m in zip(shape, most))

    if isinstance(grid, str) and grid == "slabs":
        return ranks, 1
    def ghosts(shape):
        total = 0.0
        for n, length, wraps in zip(shape, lengths, periodic):
            if n > 1:
                total += (2.0 if wraps or n > 2 else 1.0) * reach * n / length
        return total

    if isinstance(grid, str) and grid == "auto":
        if ranks == 1 or len(extents) < 2 or (fits((ranks, 1)) and ghosts((ranks, 1)) <= MAX_SLAB_GHOSTS):
            return ranks, 1

        shapes = [(a, ranks // a) for a in range(ranks, 0, -1) if ranks % a == 0]
        fitting = [shape for shape in shapes if fits(shape)]
        if not fitting:
            raise SceneError(f"{ranks} ranks need boxes at least {reach:.4g} m (the halo reach, 2 R_max + skin) along "
                             f"each cut direction: along the decomposition axis ({lengths[0]:.4g} m) at most "
                             f"{most[0]}, across it ({lengths[1]:.4g} m) at most {most[1]}, and no grid of "
                             f"{ranks} fits (at most {most[0] * most[1]} ranks)", key="ranks")
        return min(fitting, key=lambda shape: (ghosts(shape), shape[1]))
    try:
        shape = tuple(int(n) for n in grid)
    except (TypeError, ValueError):
        shape = ()
    if len(shape) != 2 or min(shape) < 1 or shape[0] * shape[1] != ranks or any(
            float(n) != float(g) for n, g in zip(shape, grid)):
        raise SceneError(f"decomposition must be \"auto\", \"slabs\" or [boxes along the axis, boxes across it] "
                         f"whose product is the {ranks} ranks, got {grid!r}", key="decomposition")
    if shape[1] > 1 and len(extents) < 2:
        raise SceneError("this scene has no direction across its axis to cut", key="decomposition")
    return shape


def across_axis(axis, gravity) -> np.ndarray:
    """The second cut direction: at right angles to ``axis`` and to gravity (a drum's bed then
    spans it from wall to wall: horizontal, across the drum), or, with gravity along the axis
    or none, the world axis most nearly at right angles to it; (3,) unit float64."""
    axis = np.asarray(axis, dtype=np.float64)
    axis = axis / np.linalg.norm(axis)
    across = np.cross(np.asarray(gravity, dtype=np.float64), axis)
    if not np.linalg.norm(across) > 1e-9 * max(1.0, float(np.linalg.norm(gravity))):
        world = np.eye(3)[int(np.argmin(np.abs(axis)))]
        across = world - (world @ axis) * axis
    return across / np.linalg.norm(across)


def _spread(edges: np.ndarray, thickness: float) -> np.ndarray:
    """The inner cuts moved as little as possible so that every slab is at least ``thickness``
    thick (the outer edges fixed): a forward pass pushes cuts up, a backward pass pulls them down."""
    edges = np.asarray(edges, dtype=np.float64).copy()
    ranks = len(edges) - 1
    for i in range(1, ranks):
        edges[i] = max(edges[i], edges[i - 1] + thickness)
    for i in range(ranks - 1, 0, -1):
        edges[i] = min(edges[i], edges[i + 1] - thickness)
    return edges


def axis_extent(walls, periodic, axis, outflows=()) -> tuple[float, float, bool]:
    """(low, high, periodic) of a scene's domain along a decomposition axis, m from the origin:
    its periodic cell (``periodic``: anything with ``axis``, ``origin``, ``length``, as the
    builder's ``PeriodicSpec``; or None), or the end walls across it (planes of ``walls`` facing
    along the axis on both sides, a drum's cylinder at right angles to it) or outlets (``outflows``: planes across it past which grains
    leave, as a kiln's open discharge end; ``warpdem.scene.flows.OutflowSpec``). A scene open
    along the axis has no place to cut: a clear error."""
    axis = np.asarray(axis, dtype=np.float64)
    axis = axis / np.linalg.norm(axis)
    if periodic is not None:
        along = float(np.asarray(periodic.axis, dtype=np.float64) @ axis)
        if abs(abs(along) - 1.0) < 1e-9:
            start = float(np.asarray(periodic.origin, dtype=np.float64) @ axis)
            low, high = sorted((start, start + float(periodic.length) * along))
            return low, high, True
    lows, highs = [], []
    # (a wall's direction points into the domain, an outlet's out of it: grains past it leave)
    planes = [(wall, 1.0) for wall in walls] + [(outlet, -1.0) for outlet in outflows]
    for plane, inward in planes:
        if getattr(plane, "kind", None) != "plane":
            continue
        facing = inward * float(np.asarray(plane.direction, dtype=np.float64) @ axis)
        if abs(abs(facing) - 1.0) > 1e-9:
            continue
        at = float(np.asarray(plane.point, dtype=np.float64) @ axis)
        (lows if facing > 0.0 else highs).append(at)
    for wall in walls:  # a drum (grains inside a cylinder at right angles to the axis) spans 2 r across it
        if getattr(wall, "kind", None) == "cylinder" and getattr(wall, "side", "inside") == "inside" and \
                abs(float(np.asarray(wall.direction, dtype=np.float64) @ axis)) < 1e-9:
            at = float(np.asarray(wall.point, dtype=np.float64) @ axis)
            lows.append(at - abs(float(wall.radius)))
            highs.append(at + abs(float(wall.radius)))
    if lows and highs:
        return max(lows), min(highs), False
    raise SceneError(f"the decomposition axis {np.round(axis, 6).tolist()} is neither periodic nor closed by walls "
                     "or outlets across it at both ends: there is no extent to cut into slabs (make it periodic, "
                     "add end walls, or choose another axis)", key="decomposition.axis")


def slab_count_limit(length: float, reach: float) -> int:
    """The most slabs of at least ``reach`` that ``length`` holds."""
    return max(1, int(math.floor(length / reach + 1e-12)))
