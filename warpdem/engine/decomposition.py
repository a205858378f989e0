"""Slab domain decomposition: which process owns a grain, which grains it holds as ghosts.

A distributed run (``mpiexec -n N``) splits the domain into N slabs along one axis, the drum's
axis by default: every slab then holds whole cross-sections, so a bed lying in the lower half
of the drum loads every slab alike, and the axial loads that do change (segregation, a kiln's
bed depth along its length) are what the load balancer moves the cuts for. Rank r owns the
grains whose centres lie in [edges[r], edges[r+1]) along the axis (the first and last slabs
extend to -inf and +inf on a closed axis; a periodic axis wraps) and holds as *ghosts* copies
of the other ranks' grains within ``reach`` (2 R_max + skin: the neighbour lists' reach) of its
slab's faces, so that every contact of an owned grain is found on its rank. A slab is at least
``reach`` thick, so ghosts come from the two adjacent slabs only (on a periodic axis with two
ranks, from the one other rank across both faces, its far-side copies shifted by the period).

How the engine uses it (each step of a distributed run; the pieces not yet built are marked):

1. the owners send their ghosts' state (centre, velocity, spin: what the contact law reads)
   after the predictor, so that the forces are evaluated at the same predicted state on every
   rank (``halo_rows`` says which rows go to which rank; not built: the exchange inside the step);
2. every rank computes the contacts of its owned grains, ghosts included as partners; a pair
   across a face is computed on both ranks from bitwise the same inputs, and its spring lives
   with the lower stable id on both, as the half lists keep it now, so both ranks carry the same
   spring without exchanging it; forces on ghosts are discarded;
3. between graph replays, grains whose centres crossed a face migrate (``Population.remove``
   with their rows gathered, ``insert(ids=...)`` on the neighbour: ``warpdem.engine.population``
   says how; not built: carrying their Gear rows and springs over), and the ghost sets are
   recomputed with the neighbour lists;
4. every so often the cuts move (``balanced``) to even out the load, weighted by grains and
   their contacts.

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


@dataclass(frozen=True)
class SlabDecomposition:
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
    along the axis on both sides) or outlets (``outflows``: planes across it past which grains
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
    if lows and highs:
        return max(lows), min(highs), False
    raise SceneError(f"the decomposition axis {np.round(axis, 6).tolist()} is neither periodic nor closed by walls "
                     "or outlets across it at both ends: there is no extent to cut into slabs (make it periodic, "
                     "add end walls, or choose another axis)", key="decomposition.axis")


def slab_count_limit(length: float, reach: float) -> int:
    """The most slabs of at least ``reach`` that ``length`` holds."""
    return max(1, int(math.floor(length / reach + 1e-12)))
