"""One rank's part of a run over MPI ranks: slabs or boxes, halos exchanged every step, grains migrating.

``DistributedSimulation(builder, comm, dt=...)`` splits the builder's grains into slabs along
its axis, or into a grid of boxes cut across it too where slabs would be thin (``grid``:
``warpdem.engine.decomposition.choose_grid``), keeps the rank's own grains and its ghosts (the other ranks'
grains within ``2 R_max + halo_skin`` of its faces) in one ``Simulation`` of its own, their rows
in stable-id order so that every pair is evaluated from the same grain on every rank (the half
lists own a pair on its lower row), and steps it with the ghosts' state brought from their
owners after every prediction:

    predict -> exchange -> [forces -> correct (+ the next prediction) -> clock -> exchange] x steps

The exchange (``_exchange``: one gather and one scatter launch a neighbour, ``kernels/halo.py``,
staged on the host) overwrites each ghost's evaluation state (centre, velocity, spin: what the
contact law reads) and its state rows with its owner's, and adds the move to the ghost's
displacement since the list build, so that this rank's lists rebuild when they should. A pair
across a face is then computed on both ranks from bitwise the same inputs, its spring kept on
both alike; the forces on ghosts are discarded (their rows are overwritten before anything reads
them). The Gear start exchanges its accelerations at t0 too.

Every so often (``_check``: 10 to 100 steps, sooner the faster grains drift along the axis) the
ranks agree (one all-reduce) on the largest move along a cut direction since the halos were
built (the ghosts are chosen by their distance from the faces along it: a drum's turning,
across its axis, costs no rebuilds where only the axis is cut); before it could pass half the halos' skin, ``_refresh`` sends every
grain whose centre crossed a face to its new owner with its Gear rows and the springs of its
contacts, and each rank changes its Simulation in place (``_adopt_in_place``: the rows it no
longer holds dropped, arrivals and new ghosts appended, every row put back in stable-id order,
the springs seeded); a resume makes it anew from records (``_adopt``). Checkpoints (``write_checkpoint``, one file a rank) resume on any
number of ranks (``resume``) by the same adoption. On the CPU a run is bitwise a one-process
run's, through rebuilds and checkpoints, as long as its sums keep one order (the atomic
additions of a GPU change it, as they change a one-process run between two launches).

The cuts start at the quantiles of the grains along the axis (``cuts="balanced"``) and the load
balancer moves them (``_balance``, at a rebuild) when the largest rank's load, a grain 1 plus 1
a contact, passes ``balance_threshold`` times the mean: the ranks look every
``balance_every_checks`` checks, sum their histograms of the load along the axis and place the
same cuts from the sum, each within its neighbours' old cuts so that grains migrate to a
neighbour at most.

Inflows and outflows (a kiln: ``_flows_pass``, every ``flows.interval`` steps, at the steps of
a one-process run): every rank keeps the same books (``warpdem.engine.flows.Flows``, whose
inflows draw the same seeded positions on every rank); the grains past an outlet are flagged on
their owner, their records go to every rank; a drawn position is blocked where any rank finds a
grain that stays within reach of it; the grains fed in take the next stable ids (never reused,
any 64-bit value in the exchange and the checkpoints); then every rank drops the leaving grains'
rows (own and ghost copies; their springs go from their partners' rows too) and appends the fed
grains its slab owns or holds as ghosts, in place (``_change_in_place``). The ownership check
follows the ids inside (``id_checksum``). On the CPU the kiln on 2 ranks is bitwise the kiln on
1 rank, through a checkpoint resumed on 1 or 2, where both rebuild at the same steps.

Not yet: NCCL between the GPUs of a node, reordering by cell (``sort_interval = 0``), EPSD rolling springs.
"""

from __future__ import annotations

import dataclasses
import hashlib
import io
import json
import time
from pathlib import Path

import numpy as np
import warp as wp

from warpdem.engine.decomposition import (GridDecomposition, SlabDecomposition, across_axis, axis_extent,
                                          choose_grid)
from warpdem.engine.flows import DEFAULT_INTERVAL, flows_for
from warpdem.engine.population import LeftGrains
from warpdem.engine.halo import send_plan
from warpdem.engine.neighbors import DEFAULT_SKIN_FRACTION
from warpdem.engine.simulation import Simulation
from warpdem.errors import SceneError, SimulationError
from warpdem.io.files import write_atomic
from warpdem.kernels import halo as halo_kernels
from warpdem.kernels.status import HALT_NEIGHBOR_OVERFLOW, HALT_STASH_OVERFLOW, STATUS_HALT

EXCHANGE_TAG = 7101
GRAIN_FIELDS = ("position", "velocity", "angular_velocity", "orientation", "radius", "material")
"""A grain's per-particle arrays, as the builder and the State both name them."""
STATE_FIELDS = GRAIN_FIELDS + ("ids",)
"""A grain's record as a rebuild needs it (``ids``: its stable id)."""
DERIVATIVE_FIELDS = ("translational_derivatives", "rotational_derivatives")
ENTERING_FIELDS = ("ids", "position", "velocity", "radius", "material")
"""What a flows pass knows of a grain it feeds (the rest: ``DistributedSimulation._entering_records``)."""
"""The integrator's rows a grain carries to its new owner (per grain: (K, 3))."""
CLOCK_ARRAYS = ("time", "step", "wall_velocity", "wall_angular_velocity", "wall_start_time", "wall_start_center",
                "wall_start_rotation")
"""The State's arrays of the whole run (the same on every rank) that a rebuild carries over."""
BALANCE_THRESHOLD = 1.05
"""The largest rank's load over the mean past which the cuts move (``DistributedSimulation``'s
``balance_threshold``): 5 % of every rank's step spent waiting for the largest."""
BALANCE_BINS = 1024
"""Bins along the axis of the load histogram the ranks add up to place the cuts."""
BALANCE_EVERY_CHECKS = 10
"""Checks of the moves (``_check``: 10-100 steps each) between two looks at the grains' balance."""
REBUILD_FRACTION = 0.4
"""A rebuild of the halos comes before a grain could have moved this share of the halos' skin
along the cut axis (the limit is a half: two grains closing in from both sides): the margin
beyond twice the largest speed's reach over the next check, for a grain kicked faster still.
(A quarter gave 4 rebuilds in 1200 steps of a falling 40k-grain drum, each ~70 ms a rank.)"""


class DistributedSimulation:
    """The grains of one rank and its ghosts, stepped with the ghosts' state from their owners."""

    def __init__(self, builder, comm, *, axis=(1.0, 0.0, 0.0), device=None, use_graph: bool = True,
                 halo_skin: float | None = None, balance_threshold: float | None = BALANCE_THRESHOLD,
                 cuts="balanced", grid="auto", across=None, ids=None, check_overlaps: bool = True, **options):
        if options.get("dt", "auto") == "auto":
            raise SceneError("a distributed run needs dt given in seconds for now (each rank's 'auto' would see its "
                             "own grains only)", key="simulation.dt")
        if getattr(builder, "initial_contacts", None) is not None:
            raise SceneError("initial contacts are not carried into a distributed run yet", key="initial_contacts")
        self.comm = comm
        self.rank, self.size = comm.Get_rank(), comm.Get_size()
        grains = builder.particle_arrays()
        self.global_count = len(grains["radius"])
        """Grains inside now, over every rank (inflows and outflows change it)."""
        if self.global_count == 0:
            raise SceneError("a distributed run needs grains", key="particles")
        ids = np.arange(self.global_count, dtype=np.int64) if ids is None else np.asarray(ids, dtype=np.int64)
        self._id_checksum = id_checksum(ids)
        """``id_checksum`` of the ids of every grain inside (kept as grains enter and leave)."""
        self.next_id = int(ids.max()) + 1
        """The stable id the next grain fed in takes (the same on every rank: ids are never reused)."""
        self._check_same_scene(builder, grains)
        skin = options.pop("neighbor_skin", "auto")
        if skin == "auto":
            skin = DEFAULT_SKIN_FRACTION * float(grains["radius"].min())
        self.skin = float(skin)
        """The neighbour lists' skin, m."""
        r_max = float(grains["radius"].max())
        self.halo_skin = max(2.0 * self.skin, 2.0 * r_max) if halo_skin is None else float(halo_skin)
        """The halos' skin, m: ghosts are the grains within 2 R_max + halo_skin of a face. The
        halos are rebuilt before any grain has moved half of it along the cut axis (``_check``:
        a rebuild comes when the move so far plus twice the largest speed over the next
        ``check_interval`` steps would pass ``REBUILD_FRACTION`` of it), so every grain that can
        touch an owned one before the next rebuild is on the rank. Default: a grain's diameter
        (at least twice the lists' skin): rebuilds (a trade of records and a permutation of
        every row on each rank) cost far more than the thicker halo (docs/performance.md, "Runs over MPI ranks")."""
        if not self.halo_skin >= self.skin:
            raise SceneError(f"halo_skin {self.halo_skin!r} m must be at least the lists' skin {self.skin:g} m",
                             key="halo_skin")
        reach = 2.0 * r_max + self.halo_skin
        self.decomposition = self._decompose(builder, grains, axis, across, reach, grid, cuts)
        """The boxes and who owns them (``GridDecomposition``: slabs along ``axis``, cut across
        too where ``grid`` asks or slabs would be too thin); the load balancer moves its cuts."""
        self._builder, self._device, self._options, self._use_graph = builder, device, options, use_graph
        d = self.decomposition
        owners = d.owner(grains["position"])
        mine = owners == self.rank
        records = {name: grains[name][mine] for name in GRAIN_FIELDS}
        records["ids"] = ids[mine]
        self._build(records, *self._ghosts_of(records), pairs=np.zeros((0, 2), np.int64), springs=np.zeros((0, 3)),
                    check_overlaps=check_overlaps)
        # The integrator's start-up again, the ghosts' accelerations at t0 from their owners (the
        # Gear start steps every row along its Taylor trajectory to t0 +- dt: a ghost's own
        # acceleration, short of its partners beyond the halo, would move it wrongly).
        self.sim.integrator.start(self.sim, share_accelerations=lambda *rows: self._exchange_rows(list(rows)))
        if balance_threshold is not None and not balance_threshold >= 1.0:
            raise SceneError(f"balance_threshold must be >= 1 (the largest rank's load over the mean) or None, got "
                             f"{balance_threshold!r}", key="balance_threshold")
        self.balance_threshold = balance_threshold
        """The load balancer moves the cuts when the largest rank's load (grains plus contacts)
        is this many times the mean (None: the cuts stay)."""
        self.rebalances = 0
        """How many times the load balancer moved the cuts."""
        self._checks = 0
        self._balance_floor, self._after_balance = 1.0, False
        """The imbalance the last move of the cuts left (the balancer looks again only when the
        load has drifted past it: with indivisible grains it cannot always reach the threshold)."""
        self.refreshes = 0
        """How many times the halos were rebuilt and grains migrated (``_refresh``)."""
        self.refresh_seconds = 0.0
        """Wall-clock seconds this rank spent in those rebuilds (the trade of records included)."""
        self._interval = self.check_interval
        self._steps_to_check = self._interval
        """Steps before the next check of the moves (``_check``)."""
        self._refresh_due = False
        """Whether the halos are rebuilt before the next step (decided at a check)."""
        self.flows = None
        """The inflows and outflows (``warpdem.engine.flows.Flows``), the same books on every rank,
        or None (a closed batch): ``_flows_pass`` every ``flows.interval`` steps."""
        if self.sim.model.has_flows:
            self.flows = flows_for(self.sim, int(options.get("flow_interval", DEFAULT_INTERVAL)),
                                   grains=dict(material=grains["material"], radius=grains["radius"]),
                                   count_inside=self._class_counts)
        self.flow_passes = 0
        """How many flows passes ran (``_flows_pass``)."""
        self._check_ownership()

    def _decompose(self, builder, grains: dict, axis, across, reach: float, grid, cuts) -> GridDecomposition:
        """The ranks' boxes (``decomposition.choose_grid``): slabs along ``axis`` between the
        scene's ends along it (``axis_extent``), cut ``across`` it too (default: at right angles
        to the axis and gravity) between its walls there, or the grains' span where none bounds
        it (the outer boxes reach to infinity: the span only places the cuts); each direction's
        cuts at the grains' quantiles along it (``cuts="balanced"``) or even (``"uniform"``)."""
        if not (isinstance(cuts, str) and cuts in ("balanced", "uniform")):
            raise SceneError(f"cuts must be \"balanced\" (at the quantiles of the grains along the axis) or "
                             f"\"uniform\", got {cuts!r}", key="cuts")
        periodic_cell, outflows = getattr(builder, "periodic", None), getattr(builder, "outflows", ())
        directions = [np.asarray(axis, dtype=np.float64) / np.linalg.norm(axis)]
        extents = [axis_extent(builder.walls, periodic_cell, directions[0], outflows)]
        across = across_axis(directions[0], builder.gravity) if across is None else np.asarray(across, np.float64)
        if not (across.shape == (3,) and np.linalg.norm(across) > 0.0
                and abs(float(across @ directions[0])) < 1e-9 * np.linalg.norm(across)):
            raise SceneError(f"the second cut direction must be a 3-vector at right angles to the axis "
                             f"{np.round(directions[0], 6).tolist()}, got {np.asarray(across).tolist()}", key="across")
        directions.append(across / np.linalg.norm(across))
        try:
            extents.append(axis_extent(builder.walls, periodic_cell, directions[1], outflows))
        except SceneError:
            along = grains["position"] @ directions[1]
            extents.append((float(along.min() - grains["radius"].max()), float(along.max() + grains["radius"].max()),
                            False))
        shape = choose_grid(self.size, [(high - low, periodic) for low, high, periodic in extents], reach, grid)
        slabs = []
        for k, (direction, (low, high, periodic), boxes) in enumerate(zip(directions, extents, shape)):
            if boxes == 1 and (k > 0 or shape[1] > 1):
                continue  # (a direction not cut: the first one stays for a run of one rank)
            if cuts == "balanced":  # (every rank sees every grain here: their quantiles, no contacts yet)
                slabs.append(SlabDecomposition.balanced(boxes, direction, low, high, reach, grains["position"],
                                                        periodic=periodic))
            else:
                slabs.append(SlabDecomposition.uniform(boxes, direction, low, high, reach, periodic))
        return GridDecomposition(tuple(slabs))

    def _check_same_scene(self, builder, grains: dict) -> None:
        """Every rank must start from the same scene (each decides alone what it owns): their
        digests compared, a clear error on every rank where they differ (no rank left waiting)."""
        digest = hashlib.sha256()
        for name in ("position", "velocity", "angular_velocity", "radius", "material"):
            digest.update(np.ascontiguousarray(grains[name]).tobytes())
        for wall in builder.walls:
            digest.update(repr((wall.kind, np.asarray(wall.point).tolist(), np.asarray(wall.direction).tolist(),
                                wall.radius, wall.material, len(wall.sphere_positions))).encode())
        periodic = getattr(builder, "periodic", None)
        digest.update(repr(None if periodic is None else (np.asarray(periodic.axis).tolist(), periodic.length,
                                                          np.asarray(periodic.origin).tolist())).encode())
        digest.update(repr(sorted(builder.materials)).encode())
        mine = digest.hexdigest()[:16]
        everyone = self.comm.allgather(mine) if self.size > 1 else [mine]
        differing = [r for r, d in enumerate(everyone) if d != everyone[0]]
        if differing:
            raise SceneError(f"rank {self.rank}: the ranks do not build the same scene (ranks {differing} differ from "
                             f"rank 0: grains, walls, periodicity or materials); every rank must build it alike, "
                             "e.g. from the same file and seed", key="particles")

    # ------------------------------------------------------------------ the local grains

    def _ghosts_of(self, owned: dict) -> tuple[dict, dict]:
        """(ghost records by source rank, the rows of ``owned`` each neighbour gets as ghosts):
        each rank sends its neighbours its grains within reach of their slabs."""
        sends = ghost_rows(self.decomposition, self.rank, owned["position"])
        outgoing = {dest: {name: values[rows] for name, values in owned.items()} for dest, rows in sends.items()}
        return self._trade(outgoing), sends

    def _trade(self, outgoing: dict) -> dict:
        """Python objects to each neighbour and from each (pickled: the rare rebuilds only)."""
        received = {}
        for other in sorted(outgoing):
            received[other] = self.comm.sendrecv(outgoing[other], dest=other, source=other, sendtag=EXCHANGE_TAG + 1,
                                                 recvtag=EXCHANGE_TAG + 1)
        return received

    def _build(self, owned: dict, ghosts: dict, sends: dict, pairs: np.ndarray, springs: np.ndarray,
               check_overlaps: bool = True) -> None:
        """This rank's Simulation of ``owned`` and ``ghosts`` (records of ids and per-grain state),
        rows in stable-id order, with the contact springs ``pairs``/``springs`` (global ids)."""
        parts = [owned] + [ghosts[s] for s in sorted(ghosts)]
        merged = {name: np.concatenate([p[name] for p in parts]) for name in owned}
        order = np.argsort(merged["ids"], kind="stable")
        merged = {name: values[order] for name, values in merged.items()}
        local_pairs = self._index_by_id(merged["ids"], owned["ids"], ghosts, sends, pairs, springs)
        builder = self._builder
        _keep_particles(builder, merged, np.arange(len(self.global_rows)))
        self._built_at_step = self._predicted_from = -1  # (set by the caller that knows the step: ``_adopt``)
        """``_predicted_from``: the step at which the evaluation state was last left unwritten (a
        build, a flows pass): until the next step the State is what the checks read."""
        builder.initial_contacts = None
        pairs, springs = self._built_contacts
        if len(pairs):
            builder.set_initial_contacts(local_pairs, springs)
        # A rebuild mid-run (springs given) checks no overlaps: the grains press on each other and
        # on walls that have moved since t = 0, where the check would look for them.
        model = builder.finalize(self._device, check_overlaps=check_overlaps and not len(pairs))
        # No start-up evaluations here: the first build's come after it, with the ghosts'
        # accelerations exchanged (``__init__``), and a rebuild carries the Gear rows (``_adopt``).
        self.sim = Simulation(model, neighbor_skin=self.skin, sort_interval=0, use_graph=self._use_graph,
                              start_integrator=False, **self._options)
        if self.sim.neighbors.skin < self.skin:
            raise SimulationError(f"rank {self.rank}: its lists' skin {self.sim.neighbors.skin:.4g} m is below the "
                                  f"{self.skin:.4g} m the halos assume")
        self._start_host = merged["position"][self.owned_rows].astype(np.float64)
        """Where the own grains were when the halos were built (m; ``_start`` on the device)."""
        self._index_rows()
        self._extremes = wp.zeros(2 * len(self.decomposition.cuts), dtype=wp.float32, device=self.sim.device)

    def _index_by_id(self, ids: np.ndarray, owned_ids: np.ndarray, ghosts: dict, sends: dict, pairs: np.ndarray,
                     springs: np.ndarray) -> np.ndarray:
        """The rows of a build (``_build``, ``_adopt_in_place``): ``ids`` the global id of each
        local row (ascending), of which ``owned_ids`` this rank's own, ``ghosts`` the records by
        source rank, ``sends`` the rows of ``owned_ids`` each neighbour gets; the springs
        ``pairs``/``springs`` (global ids, a pair seen from both sides kept once) that both ends
        of are here kept as ``_built_contacts``. Their pairs in local rows back (a wall's key < 0
        kept), (K, 2) int64."""
        self.global_rows = ids
        """Global id of each local row (increasing: rows keep the stable-id order)."""
        self.owned_rows = np.sort(np.searchsorted(ids, owned_ids))
        """Local rows of the grains this rank owns."""
        self._receive = {s: np.searchsorted(ids, ghosts[s]["ids"]) for s in sorted(ghosts)}
        self._send = {dest: np.searchsorted(ids, owned_ids[rows]) for dest, rows in sends.items()}
        if len(pairs):
            _, first = np.unique(pairs, axis=0, return_index=True)
            pairs, springs = pairs[first], springs[first]
        known = np.isin(pairs[:, 0], ids) & ((pairs[:, 1] < 0) | np.isin(pairs[:, 1], ids))
        pairs = pairs[known].astype(np.int64).reshape(-1, 2)
        self._built_contacts = (pairs, np.asarray(springs[known], np.float64).reshape(-1, 3))
        """The springs this build carried (global ids): ``global_contacts`` until the next step."""
        if not len(pairs):
            return np.zeros((0, 2), np.int64)
        return np.stack([np.searchsorted(ids, pairs[:, 0]),
                         np.where(pairs[:, 1] >= 0, np.searchsorted(ids, np.maximum(pairs[:, 1], 0)), pairs[:, 1])],
                        axis=1)

    def _index_rows(self) -> None:
        """The device copies of the rows the exchange and the checks read (``_send``,
        ``_receive``, ``owned_rows``, the halo build's centres), after a build or a flows pass."""
        self._neighbours = sorted(set(self._send) | set(self._receive))
        self._buffers: dict = {}
        device = self.sim.device
        self._device_rows = {("send", r): wp.array(rows.astype(np.int32), dtype=wp.int32, device=device)
                             for r, rows in self._send.items()}
        self._device_rows.update({("receive", r): wp.array(rows.astype(np.int32), dtype=wp.int32, device=device)
                                  for r, rows in self._receive.items()})
        self._owned_device = wp.array(self.owned_rows.astype(np.int32), dtype=wp.int32, device=device)
        self._start = wp.array(self._start_host, dtype=wp.vec3d, device=device)

    def owned_records(self) -> tuple[dict, np.ndarray, np.ndarray]:
        """This rank's own grains as records (ids, state, Gear rows) and the springs of every
        contact that involves one of them (global ids; a pair across a face is on both ranks)."""
        state, rows = self.sim.state, self.owned_rows
        records = {name: getattr(state, name).numpy()[rows] for name in GRAIN_FIELDS}
        records["ids"] = self.global_rows[rows]
        records["translational_derivatives"] = np.swapaxes(state.translational_derivatives.numpy()[:, rows], 0, 1)
        records["rotational_derivatives"] = np.swapaxes(state.rotational_derivatives.numpy()[:, rows], 0, 1)
        if self.sim.neighbors.rolling_springs:
            raise SimulationError("a distributed run does not carry EPSD rolling springs across ranks yet")
        pairs, springs = self.global_contacts()
        mine = np.isin(pairs[:, 0], records["ids"]) | np.isin(pairs[:, 1], records["ids"])
        return records, pairs[mine], springs[mine]

    def global_contacts(self) -> tuple[np.ndarray, np.ndarray]:
        """``Simulation.contact_springs`` of this rank's grains and ghosts in global ids (a wall's
        key < 0 kept); just after a rebuild, before a step has run (a flows pass ends its run of
        steps with one), the springs the rebuild carried: the contacts touching at the last step."""
        if self.sim.step_count == self._built_at_step:
            return self._built_contacts
        pairs, springs = self.sim.contact_springs()
        ids = self.global_rows
        pairs = np.stack([ids[pairs[:, 0]], np.where(pairs[:, 1] >= 0, ids[np.maximum(pairs[:, 1], 0)], pairs[:, 1])],
                         axis=1) if len(pairs) else np.zeros((0, 2), np.int64)
        return pairs, springs

    def _refresh(self, removed: np.ndarray | None = None, entering: dict | None = None) -> None:
        """Grains across a face go to their new owners with their Gear rows and springs, the
        halos are rebuilt, and each rank's Simulation takes its new grains in place
        (``_adopt_in_place``; made anew, ``_adopt``, where ``migrate_in_place`` is off or a flows
        pass rebuilds: time, wall motion, Gear rows and springs carried over): the run goes on
        as if nothing happened, but for the predictor, which restarts from the state. A flows pass (``_flows_pass``) gives
        the ids of the grains that left (``removed``: gone with their springs, from their
        partners' too) and the records of those fed in (``entering``, the same on every rank:
        each keeps those its slab owns)."""
        started = time.perf_counter()
        old = self.sim
        records, pairs, springs = self.owned_records()
        if removed is not None and len(removed):
            staying = ~np.isin(records["ids"], removed)
            records = {name: values[staying] for name, values in records.items()}
            gone = np.isin(pairs[:, 0], removed) | np.isin(pairs[:, 1], removed)
            pairs, springs = pairs[~gone], springs[~gone]
        self._balance(records, pairs)
        owners = self.decomposition.owner(records["position"])
        neighbours = self.decomposition.neighbours(self.rank)
        flown = np.array([0 if set(np.unique(owners).tolist()) <= set(neighbours) | {self.rank} else 1])
        self._allreduce(flown, "max")  # (every rank stops alike: none is left waiting in the trade)
        if flown[0]:
            raise SimulationError("a grain crossed a whole slab between two rebuilds of the halos")
        outgoing = {}
        for dest in neighbours:
            leaving = owners == dest
            ids = records["ids"][leaving]
            theirs = np.isin(pairs[:, 0], ids) | np.isin(pairs[:, 1], ids)
            outgoing[dest] = ({name: values[leaving] for name, values in records.items()}, pairs[theirs], springs[theirs])
        arrived = self._trade(outgoing)
        staying = owners == self.rank
        parts = [{name: values[staying] for name, values in records.items()}] + [arrived[s][0] for s in sorted(arrived)]
        if entering is not None and len(entering["ids"]):
            mine = self.decomposition.owner(entering["position"]) == self.rank
            parts.append(self._entering_records({name: values[mine] for name, values in entering.items()}))
        owned = {name: np.concatenate([p[name] for p in parts]) for name in records}
        order = np.argsort(owned["ids"], kind="stable")
        owned = {name: values[order] for name, values in owned.items()}
        all_pairs = np.concatenate([pairs] + [arrived[s][1] for s in sorted(arrived)])
        all_springs = np.concatenate([springs] + [arrived[s][2] for s in sorted(arrived)])
        if self.migrate_in_place and removed is None and entering is None:
            self._adopt_in_place(owned, all_pairs, all_springs)
        else:
            self._adopt(owned, all_pairs, all_springs, self._clock(), old.step_count)
        self.refreshes += 1
        self.refresh_seconds += time.perf_counter() - started
        self._check_ownership()

    # ------------------------------------------------------------------ inflows and outflows

    def _flows_pass(self) -> bool:
        """The one-process pass of the inflows and outflows (``Flows.apply``) over the ranks, at
        the same steps: each rank flags its own grains past an outlet (the same kernel), the
        records of all the leaving grains go to every rank (in id order), which books them alike;
        each inflow draws the same positions on every rank (one seeded generator each, the same
        on all), and a position is blocked where any rank finds a grain that stays (its own or a
        ghost: the rank whose slab holds the position sees every grain that could touch it) or a
        grain fed before it in this pass; the grains fed in take the next stable ids. Then the
        leaving grains go and the fed ones come, in place (``_change_in_place``; or with a
        rebuild of every rank's Simulation, ``_refresh``, where ``flows_in_place`` is off).
        Whether any grain came or went back."""
        sim, flows = self.sim, self.flows
        time = sim.time
        population = sim.population
        population.mark(flows.outlets)
        leaving, escaped = population.marked()
        found = population.marked_grains() if leaving + escaped else None
        population.clear_marks()
        mine = {}
        if found is not None:
            owned = np.zeros(len(self.global_rows), dtype=bool)
            owned[self.owned_rows] = True
            keep = owned[found.ids]  # (a rank's local ids are its rows: each pass numbers them so)
            mine = {f.name: getattr(found, f.name)[keep] for f in dataclasses.fields(found)}
            mine["ids"] = self.global_rows[mine["ids"]]
        parts = [p for p in (self.comm.allgather(mine) if self.size > 1 else [mine]) if p]
        left = None
        if parts:
            merged = {name: np.concatenate([p[name] for p in parts]) for name in parts[0]}
            order = np.argsort(merged["ids"], kind="stable")
            left = LeftGrains(**{name: values[order] for name, values in merged.items()})
            flows.stop_if_escaped(left, time)  # (every rank alike: they all hold the records)
            flows.record(left, time)
        removed = left.ids if left is not None else np.zeros(0, dtype=np.int64)
        entering = {name: [] for name in ENTERING_FIELDS}
        staying = []  # (the centres and radii of the grains that stay: read once, at a feed's first test)

        def blocked(candidates, radii, clearance):
            if not staying:
                kept = ~np.isin(self.global_rows, removed)
                staying.extend([sim.state.position.numpy()[kept], sim.state.radius.numpy()[kept]])
            position = np.concatenate([staying[0]] + entering["position"])
            radius = np.concatenate([staying[1]] + entering["radius"])
            flags = population.blocked(candidates, radii, clearance,
                                       position=wp.array(position, dtype=wp.vec3d, device=sim.device),
                                       radius=wp.array(radius, dtype=wp.float32, device=sim.device))
            flags = flags.astype(np.int32)
            self._allreduce(flags, "max")
            return flags.astype(bool)

        def insert(position, velocity, radius, material):
            ids = np.arange(self.next_id, self.next_id + len(position), dtype=np.int64)
            self.next_id += len(ids)
            for name, values in (("ids", ids), ("position", np.asarray(position, np.float64)),
                                 ("velocity", np.asarray(velocity, np.float64)),
                                 ("radius", np.asarray(radius, np.float32)), ("material", np.asarray(material, np.int32))):
                entering[name].append(values)
            return ids

        for inflow in flows.inflows:
            flows.feed(inflow, time, blocked, insert)
        fed = {name: np.concatenate(values) for name, values in entering.items()} if entering["ids"] else None
        if fed is not None or len(removed):
            new_ids = fed["ids"] if fed is not None else np.zeros(0, dtype=np.int64)
            self.global_count += len(new_ids) - len(removed)
            self._id_checksum = (self._id_checksum + id_checksum(new_ids) - id_checksum(removed)) % (1 << 64)
            if self.flows_in_place:
                self._change_in_place(removed, fed)
            else:
                self._refresh(removed=removed, entering=fed)
        self.flow_passes += 1
        return fed is not None or bool(len(removed))

    flows_in_place = True
    """A flows pass removes and inserts grains in this rank's Simulation (``_change_in_place``)
    instead of making it anew (``_refresh``, as a migration does): the same grains, springs and
    rows, without the build (3.4 against 14 ms a pass on the CPU kiln: docs/performance.md)."""

    def _entering_records(self, fed: dict) -> dict:
        """Fed grains' records (``ENTERING_FIELDS``) completed as a rebuild adopts them: at rest
        in spin, identity orientation, and the Gear rows ``Population.insert`` writes (zero but
        the acceleration, gravity: no contact yet)."""
        k, rows = len(fed["ids"]), self.sim.state.translational_derivatives.shape[0]
        translational = np.zeros((k, rows, 3), dtype=np.float32)
        if rows:
            translational[:, 0] = self.sim.model.gravity
        orientation = np.zeros((k, 4), dtype=np.float32)
        orientation[:, 3] = 1.0
        return dict(fed, angular_velocity=np.zeros((k, 3)), orientation=orientation,
                    translational_derivatives=translational,
                    rotational_derivatives=np.zeros((k, rows, 3), dtype=np.float32))

    def _change_in_place(self, removed: np.ndarray, fed: dict | None) -> None:
        """A flows pass's grains out and in, in this rank's Simulation: the leaving grains' rows
        (own and ghosts) dropped with ``Population.remove_rows_in_order`` (the rows that stay keep
        their stable-id order, the springs of a leaving grain go from its partners' rows too);
        the fed grains this rank owns, and those it holds as ghosts of their owners (each rank
        finds them from the fed records with the owners' send plans), appended with
        ``Population.insert`` (their ids are past every id inside: the order holds). The exchange
        lists follow by id, alike on both sides of a face; the halos' centres at their build
        stay, a fed grain's own centre added."""
        sim = self.sim
        population = sim.population
        owned = np.zeros(len(self.global_rows), dtype=bool)
        owned[self.owned_rows] = True
        send_ids = {dest: self.global_rows[rows] for dest, rows in self._send.items()}
        receive_ids = {source: self.global_rows[rows] for source, rows in self._receive.items()}
        if len(removed):
            leaving = np.isin(self.global_rows, removed)
            population.remove_rows_in_order(np.flatnonzero(leaving))
            self._start_host = self._start_host[~leaving[self.owned_rows]]
            self.global_rows, owned = self.global_rows[~leaving], owned[~leaving]
            send_ids = {dest: ids[~np.isin(ids, removed)] for dest, ids in send_ids.items()}
            receive_ids = {source: ids[~np.isin(ids, removed)] for source, ids in receive_ids.items()}
        if fed is not None:
            owners = self.decomposition.owner(fed["position"])
            local = owners == self.rank
            for owner in np.unique(owners).tolist():
                of_owner = np.flatnonzero(owners == owner)
                for dest, rows in ghost_rows(self.decomposition, owner, fed["position"][of_owner]).items():
                    sent = of_owner[rows]
                    ids = fed["ids"][sent]
                    if owner == self.rank:
                        send_ids[dest] = np.concatenate([send_ids.get(dest, np.zeros(0, np.int64)), ids])
                    if dest == self.rank:
                        local[sent] = True
                        receive_ids[owner] = np.concatenate([receive_ids.get(owner, np.zeros(0, np.int64)), ids])
            rows = np.flatnonzero(local)  # (ascending ids: fed in id order)
            if len(rows):
                population.insert(fed["position"][rows], fed["velocity"][rows], fed["radius"][rows],
                                  fed["material"][rows])
                mine = owners[rows] == self.rank
                self.global_rows = np.concatenate([self.global_rows, fed["ids"][rows]])
                owned = np.concatenate([owned, mine])
                self._start_host = np.concatenate([self._start_host, fed["position"][rows][mine]])
        sim.state.particle_order = np.arange(len(self.global_rows), dtype=np.int32)  # (local ids: the rows)
        self._predicted_from = sim.step_count
        self.owned_rows = np.flatnonzero(owned)
        self._send = {dest: np.searchsorted(self.global_rows, ids) for dest, ids in send_ids.items()}
        self._receive = {source: np.searchsorted(self.global_rows, ids) for source, ids in receive_ids.items()}
        self._index_rows()
        self._check_ownership()

    def _class_counts(self, flows) -> np.ndarray:
        """Grains inside per class of the flows' books (``Flows.classes``), over every rank."""
        state, rows = self.sim.state, self.owned_rows
        index = flows.class_of(state.material.numpy()[rows], state.radius.numpy()[rows])
        counts = np.bincount(index, minlength=len(flows.classes)).astype(np.int64)
        self._allreduce(counts, "sum")
        return counts

    def _balance(self, records: dict, pairs: np.ndarray) -> None:
        """Move the cuts (``GridDecomposition.rebalanced``) where the largest rank's load, a grain
        1 plus 1 per contact (``decomposition.CONTACT_WEIGHT``), passes ``balance_threshold`` times
        the mean: every rank bins its own grains' load along each cut direction, the histograms
        are summed (exact: whole numbers), and every rank places the same cuts from the sums."""
        if self.balance_threshold is None or self.size == 1:
            return
        weights, imbalance = self._loads(records["ids"], pairs)
        if not imbalance > self.balance_threshold:
            return
        histograms = self.decomposition.histograms(records["position"], weights, BALANCE_BINS)
        for histogram in histograms:
            self._allreduce(histogram, "sum")
        moved = self.decomposition.rebalanced(histograms)
        if not moved.same_cuts(self.decomposition):
            self.decomposition = moved
            self.rebalances += 1
        self._after_balance = True

    def _loads(self, ids: np.ndarray, pairs: np.ndarray) -> tuple[np.ndarray, float]:
        """(the load of each grain ``ids``, 1 plus ``CONTACT_WEIGHT`` a contact among ``pairs``
        (global ids, walls < 0); the largest rank's load over the mean): every rank takes part."""
        from warpdem.engine.decomposition import CONTACT_WEIGHT

        weights = 1.0 + CONTACT_WEIGHT * contact_counts(ids, pairs).astype(np.float64)
        loads = np.zeros(self.size)
        self.comm.Allgather(np.array([float(weights.sum())]), loads)
        return weights, float(loads.max() / loads.mean()) if loads.mean() > 0 else 1.0

    def _check_ownership(self) -> None:
        """Every grain owned by exactly one rank (ownership changes only at a rebuild): the owned
        counts and the checksums of the owned ids (``id_checksum``), summed over the ranks, must
        be N and the checksum of 0 ... N-1."""
        ids = self.global_rows[self.owned_rows]
        counts = np.array([len(ids), id_checksum(ids)], dtype=np.uint64)
        self._allreduce(counts, "sum")
        n = self.global_count
        if int(counts[0]) != n or int(counts[1]) != self._id_checksum:
            raise SimulationError(f"rank {self.rank}: after rebuild {self.refreshes} the ranks own {int(counts[0])} "
                                  f"grains of {n} (a grain lost or owned twice)")

    def _adopt(self, owned: dict, pairs: np.ndarray, springs: np.ndarray, clock: dict, step_count: int) -> None:
        """This rank's Simulation made anew from its own grains' records (state, Gear rows), the
        springs of their contacts (global ids; duplicates, a pair across a face seen from both
        sides, kept once) and the clock and wall motion (``CLOCK_ARRAYS``); the ghosts from the
        neighbours."""
        ghosts, sends = self._ghosts_of({name: owned[name] for name in STATE_FIELDS})
        self._build({name: owned[name] for name in STATE_FIELDS}, ghosts, sends, pairs, springs)
        new = self.sim.state
        for name in CLOCK_ARRAYS:
            getattr(new, name).assign(clock[name])
        for name in DERIVATIVE_FIELDS:
            rows = getattr(new, name).numpy()
            rows[:, np.searchsorted(self.global_rows, owned["ids"])] = np.swapaxes(owned[name], 0, 1)
            getattr(new, name).assign(rows)
        self.sim.step_count = int(step_count)
        self._built_at_step = self._predicted_from = self.sim.step_count

    migrate_in_place = True
    """A rebuild of the halos keeps this rank's Simulation (``_adopt_in_place``: rows dropped,
    appended and put back in stable-id order, the springs seeded) instead of making it anew
    from records (``_adopt``, as a resume does); the same grains, springs and rows."""

    def _adopt_in_place(self, owned: dict, pairs: np.ndarray, springs: np.ndarray) -> None:
        """``_adopt`` in this rank's Simulation: the rows of grains it no longer holds dropped,
        the grains that arrived (their state, orientation and Gear rows from their old owners'
        records, also where one was a ghost here) and the new ghosts appended, every row put in
        stable-id order (``Population.reorder_rows``), the springs of the own grains' contacts
        seeded (``NeighborLists.seed_history``, as a build from records seeds them). Rows kept
        are those of own grains that stay and of ghosts (whose state the exchange keeps): the
        run goes on bitwise as after ``_adopt``."""
        sim = self.sim
        state, population = sim.state, sim.population
        ghosts, sends = self._ghosts_of({name: owned[name] for name in STATE_FIELDS})
        parts = [owned] + [ghosts[s] for s in sorted(ghosts)]
        new_ids = np.sort(np.concatenate([p["ids"] for p in parts]))
        old_ids = self.global_rows
        was_owned = np.zeros(len(old_ids), dtype=bool)
        was_owned[self.owned_rows] = True
        arriving = np.isin(old_ids, owned["ids"]) & ~was_owned  # (a ghost here that is now this rank's own)
        keep = np.isin(old_ids, new_ids) & ~arriving
        held = old_ids[keep]
        incoming = []
        for part, own in [(owned, True)] + [(ghosts[s], False) for s in sorted(ghosts)]:
            rows = np.flatnonzero(~np.isin(part["ids"], held))
            if len(rows):
                incoming.append(({name: values[rows] for name, values in part.items()}, own))
        for records, own in incoming:
            start = state.particle_count
            population.insert(records["position"], records["velocity"], records["radius"], records["material"],
                              angular_velocity=records["angular_velocity"])
            end = state.particle_count
            state.orientation[start:end].assign(np.asarray(records["orientation"], dtype=np.float32))
            if own:  # (a ghost's Gear rows are never read: its state comes from its owner every step)
                for name in DERIVATIVE_FIELDS:
                    rows = np.swapaxes(np.asarray(records[name], dtype=np.float32), 0, 1)
                    for k in range(rows.shape[0]):
                        getattr(state, name)[k][start:end].assign(rows[k])
        appended = np.concatenate([r["ids"] for r, _ in incoming]) if incoming else np.zeros(0, np.int64)
        rows_ids = np.concatenate([old_ids, appended])
        staying = np.concatenate([keep, np.ones(len(appended), dtype=bool)])
        new_index = np.full(len(rows_ids), len(new_ids), dtype=np.int64)
        new_index[staying] = np.searchsorted(new_ids, rows_ids[staying])
        population.reorder_rows(new_index, len(new_ids))
        state.particle_order = np.arange(len(new_ids), dtype=np.int32)  # (local ids: the rows)
        local = self._index_by_id(new_ids, owned["ids"], ghosts, sends, pairs, springs)
        sim.neighbors.seed_history(local, self._built_contacts[1])
        self._start_host = np.asarray(owned["position"], dtype=np.float64)
        self._index_rows()
        self._built_at_step = self._predicted_from = sim.step_count

    # ------------------------------------------------------------------ checkpoints

    def write_checkpoint(self, folder) -> Path:
        """Each rank writes its own grains (state, Gear rows, the springs of their contacts) and
        the clock into ``folder``/rank-R-of-N.npz, atomically; no rank gathers another's grains.
        ``resume`` reads them back on any number of ranks."""
        folder = Path(folder)
        folder.mkdir(parents=True, exist_ok=True)
        records, pairs, springs = self.owned_records()
        clock = self._clock()
        arrays = {f"grain_{name}": values for name, values in records.items()}
        arrays.update({f"clock_{name}": values for name, values in clock.items()})
        arrays.update(contact_pairs=pairs, contact_springs=springs, step_count=np.array([self.sim.step_count]),
                      ranks=np.array([self.size]), dt=np.array([self.dt]), next_id=np.array([self.next_id]))
        if self.flows is not None:  # (the books are the same on every rank: each file holds them)
            arrays["flows_meta"] = np.array(json.dumps(self.flows.meta()))
            arrays.update({f"flows_array_{name}": values for name, values in self.flows.arrays().items()})
        buffer = io.BytesIO()
        np.savez(buffer, **arrays)
        path = folder / f"rank-{self.rank}-of-{self.size}.npz"
        write_atomic(path, buffer.getvalue())
        if self.size > 1:
            self.comm.Barrier()  # the checkpoint is whole once every rank has written
        return path

    @classmethod
    def resume(cls, builder, comm, folder, **options) -> "DistributedSimulation":
        """A run from a checkpoint ``write_checkpoint`` made on any number of ranks, on
        ``comm``'s: every rank reads the files, keeps the grains its slab owns now (and the
        springs of their contacts) and goes on with their Gear rows, the clock and the walls'
        motion; bitwise the run that was not interrupted where its sums keep one order. The
        builder gives the materials, walls and periodicity (its grains are the checkpoint's)."""
        folder = Path(folder)
        files = sorted(folder.glob("rank-*-of-*.npz"))
        counts = {int(f.stem.split("-of-")[1]) for f in files}
        if not files or len(counts) != 1 or len(files) != counts.pop():
            raise SceneError(f"{folder}: no whole checkpoint (expected rank-R-of-N.npz for R = 0 ... N-1, found "
                             f"{[f.name for f in files]})", key="checkpoint")
        parts = [dict(np.load(f, allow_pickle=False)) for f in files]
        grain_names = [k[len("grain_"):] for k in parts[0] if k.startswith("grain_")]
        grains = {name: np.concatenate([p[f"grain_{name}"] for p in parts]) for name in grain_names}
        order = np.argsort(grains["ids"], kind="stable")
        grains = {name: values[order] for name, values in grains.items()}
        pairs = np.concatenate([p["contact_pairs"] for p in parts])
        springs = np.concatenate([p["contact_springs"] for p in parts])
        clock = {name: parts[0][f"clock_{name}"] for name in CLOCK_ARRAYS}
        options.setdefault("dt", float(parts[0]["dt"][0]))
        # A builder holding the checkpoint's grains (in id order, so that the decomposition and
        # the first build see them), then this rank's part of them adopted with their history.
        builder.clear_particles()
        _keep_particles(builder, grains, np.arange(len(grains["ids"])))
        # (no overlap check: the grains press on walls that have moved since t = 0, where it looks)
        run = cls(builder, comm, ids=grains["ids"], check_overlaps=False, **options)
        if "next_id" in parts[0]:
            run.next_id = int(parts[0]["next_id"][0])
        if run.flows is not None:
            if "flows_meta" not in parts[0]:
                raise SceneError(f"{folder}: the scene has inflows or outflows and the checkpoint keeps no books of "
                                 "them (written by a run without)", key="checkpoint")
            prefix = "flows_array_"
            run.flows.restore(json.loads(str(parts[0]["flows_meta"])),
                              {k[len(prefix):]: v for k, v in parts[0].items() if k.startswith(prefix)})
        mine = run.decomposition.owner(grains["position"]) == run.rank
        owned = {name: values[mine] for name, values in grains.items()}
        involved = np.isin(pairs[:, 0], owned["ids"]) | np.isin(pairs[:, 1], owned["ids"])
        run._adopt(owned, pairs[involved], springs[involved], clock, int(parts[0]["step_count"][0]))
        return run

    # ------------------------------------------------------------------ stepping

    @property
    def dt(self) -> float:
        return self.sim.dt

    @property
    def time(self) -> float:
        """Simulated time, s (the same on every rank)."""
        return self.sim.time

    @property
    def step_count(self) -> int:
        """Steps taken so far (the same on every rank)."""
        return self.sim.step_count

    def steps_for(self, duration: float) -> int:
        """Whole steps that cover ``duration`` seconds (``Simulation.steps_for``)."""
        return self.sim.steps_for(duration)

    def step(self, steps: int = 1) -> None:
        """Advance ``steps`` steps on every rank (all ranks call it with the same counts). Every
        so many steps (``_check``) the ranks agree on the largest move along the cut axis since
        the halos were built; where the next steps could take a grain past half the halos' skin,
        grains migrate and the halos are rebuilt first (``_refresh``)."""
        remaining = int(steps)
        # The first run of steps predicts afresh (the state may have been written since the last
        # call, as Simulation.step assumes); the later ones go on from the prediction the last
        # corrector left, but after a rebuild (a new Simulation).
        predict = True
        while remaining > 0:
            if self._refresh_due:
                self._refresh()
                self._refresh_due, predict = False, True
            run = min(remaining, self._steps_to_check)
            if self.flows is not None:  # (the flows' pass at the one-process run's steps)
                run = min(run, self.flows.interval - self.sim.step_count % self.flows.interval)
            self._run(run, predict)
            predict = False
            remaining -= run
            self._steps_to_check -= run
            if self.flows is not None and self.sim.step_count % self.flows.interval == 0:
                # (grains in or out: the next step predicts afresh, as after a rebuild)
                predict = self._flows_pass() or predict
            if self._steps_to_check == 0:
                self._check()

    check_interval = 10
    """The fewest steps between two checks of the grains' moves (one all-reduce each)."""
    balance_every_checks = BALANCE_EVERY_CHECKS
    """Checks between two looks at the ranks' loads (``_loads``; the load balancer)."""
    longest_check_interval = 100
    """The most steps between two checks, however slowly the grains drift along the axis."""

    def _check(self) -> None:
        """The ranks agree on the largest move and speed along the axis; a rebuild is due before
        the next steps where the move plus twice the largest speed's reach over ``check_interval``
        steps would pass ``REBUILD_FRACTION`` of the halos' skin; otherwise the next check comes
        when, at twice that speed, it could (``check_interval`` ... ``longest_check_interval``
        steps: a settled drum's grains drift slowly along it, and every check waits for the
        slowest rank)."""
        moved, speed, halted = self._agreed_motion()
        if halted:
            raise SimulationError(f"a grain got a non-finite position or velocity by step {self.sim.step_count} (t = "
                                  f"{self.sim.time:.6g} s) on one of the ranks: the time step is too large for the "
                                  "contact stiffness, or grains started far inside each other or a wall")
        if moved > 0.5 * self.halo_skin:
            raise SimulationError(f"a grain moved {moved:.4g} m along the cut axis since the halos were built, past "
                                  f"half the halos' skin ({0.5 * self.halo_skin:.4g} m), within {self._interval} "
                                  "steps: raise halo_skin (or lower check_interval)")
        budget = REBUILD_FRACTION * self.halo_skin - moved
        shortest = self.check_interval
        if budget <= 2.0 * speed * shortest * self.dt:
            self._refresh_due, self._interval = True, shortest
        elif speed > 0.0:
            self._interval = int(min(self.longest_check_interval, max(shortest, budget / (2.0 * speed * self.dt))))
        else:
            self._interval = self.longest_check_interval
        self._steps_to_check = self._interval
        self._checks += 1
        if self.balance_threshold is not None and self.size > 1 and self._checks % self.balance_every_checks == 0:
            pairs, _ = self.global_contacts()
            imbalance = self._loads(self.global_rows[self.owned_rows], pairs)[1]
            if self._after_balance:  # what the last move of the cuts achieved (a grain is indivisible)
                self._balance_floor, self._after_balance = imbalance, False
            if imbalance > max(self.balance_threshold, 1.02 * self._balance_floor):
                self._refresh_due = True  # (the rebuild moves the cuts)

    def _run(self, steps: int, predict: bool = True) -> None:
        with self.sim.subnormals_flushed():  # as Simulation.step, so that the arithmetic is the same
            self._launch_steps(steps, predict)
        # (as Simulation.step: the steps built any list a removal or a reorder of rows left to be
        # built, so a host read of the contacts before the next step must not build them again:
        # that build loads the State into the evaluation state, over the corrector's prediction)
        self.sim._completed(steps)

    def _agreed_motion(self) -> tuple[float, float, bool]:
        """(largest move along a cut direction since the halos were built, largest speed along
        one, whether any rank halted), the same on every rank."""
        sim = self.sim
        self._extremes.zero_()
        # (just after a rebuild or a flows pass, before a step, the evaluation state is not written
        # or was a scratch: the State's centres are where the grains are)
        position = sim.state.position if sim.step_count == self._predicted_from else sim.evaluation.position
        for k, axis in enumerate(self.decomposition.axes if len(self.owned_rows) else ()):
            wp.launch(halo_kernels.motion_extremes, len(self.owned_rows),
                      inputs=[self._owned_device, position, self._start, sim.state.velocity,
                              sim.model.periodic, wp.vec3d(*axis), 2 * k], outputs=[self._extremes],
                      device=sim.device)
        extremes = self._extremes.numpy().astype(np.float64)
        values = np.array([extremes[0::2].max(), extremes[1::2].max(), float(sim.status.numpy()[STATUS_HALT] != 0)])
        self._allreduce(values, "max")
        return float(values[0]), float(values[1]), bool(values[2])

    def _launch_steps(self, steps: int, predict: bool = True) -> None:
        """``steps`` steps, an exchange after each; ``predict``: the first predicts afresh (and
        its prediction is exchanged), otherwise it goes on from the last corrector's."""
        sim, integrator = self.sim, self.sim.integrator
        state, evaluation, dt = sim.state, sim.evaluation, sim.dt
        if predict:
            evaluation.stale.fill_(1)
            integrator.predict(sim.model, state, evaluation, dt, sim.status)
            self._exchange()
            # The prediction is in place (the ghosts' from their owners): a replayed step must
            # not predict again (its predictor runs under this flag, as the corrector leaves it).
            evaluation.stale.fill_(0)
        for _ in range(steps):
            self._step_once()
            self._exchange()

    def _step_once(self) -> None:
        """One step (forces, corrector, clock: one graph), redone here where this rank's lists or
        their stash overflowed (``Simulation._recover`` grows them; the halted step left the state
        as it was, and the ghosts still hold this step's values: the exchange comes after), so
        no other rank waits but for the time it takes. A non-finite state stays recorded for the
        ranks to agree on at the next check (``_check``)."""
        sim = self.sim
        while True:
            if sim.use_graph:  # one step a graph: the exchange comes between
                wp.capture_launch(sim._graph(1))
            else:
                sim._launch_step(first=False)
            status = sim.status.numpy()
            if int(status[STATUS_HALT]) not in (HALT_NEIGHBOR_OVERFLOW, HALT_STASH_OVERFLOW):
                return
            sim._recover(status)

    def _allreduce(self, values: np.ndarray, op: str) -> None:
        """``values`` (a NumPy array) reduced in place over the ranks, ``op`` "max" or "sum"."""
        if self.size > 1:
            from mpi4py import MPI

            self.comm.Allreduce(MPI.IN_PLACE, values, op=MPI.MAX if op == "max" else MPI.SUM)

    def _clock(self) -> dict:
        """The run-wide State arrays a rebuild or a checkpoint carries (``CLOCK_ARRAYS``), host copies."""
        return {name: getattr(self.sim.state, name).numpy() for name in CLOCK_ARRAYS}

    def _exchange(self) -> None:
        """Ghosts' evaluation and state rows from their owners (module docstring), the moves
        added to their displacements since the list build: one gather and one scatter launch a
        neighbour (``kernels.halo.gather_ghost_state``, ``scatter_ghost_state``)."""
        evaluation, state, device = self.sim.evaluation, self.sim.state, self.sim.device

        def pack(dest, rows, buffer):
            wp.launch(halo_kernels.gather_ghost_state, len(rows),
                      inputs=[self._device_rows[("send", dest)], evaluation.position, evaluation.velocity,
                              evaluation.angular_velocity, state.position, state.velocity, state.angular_velocity],
                      outputs=[buffer], device=device)

        def unpack(source, rows, buffer):
            wp.launch(halo_kernels.scatter_ghost_state, len(rows), inputs=[self._device_rows[("receive", source)], buffer],
                      outputs=[evaluation.position, evaluation.velocity, evaluation.angular_velocity,
                               evaluation.displacement_since_build, state.position, state.velocity,
                               state.angular_velocity], device=device)

        self._swap(pack, unpack, 18)

    def _exchange_rows(self, arrays: list) -> None:
        """The ghosts' rows of ``arrays`` (vec3 or vec3d, one row a grain) from their owners."""
        device = self.sim.device

        def pack(dest, rows, buffer):
            for k, array in enumerate(arrays):
                kernel = halo_kernels.gather_vec3d if array.dtype == wp.vec3d else halo_kernels.gather_vec3
                wp.launch(kernel, len(rows), inputs=[self._device_rows[("send", dest)], array, 3 * k],
                          outputs=[buffer], device=device)

        def unpack(source, rows, buffer):
            for k, array in enumerate(arrays):
                kernel = halo_kernels.scatter_vec3d if array.dtype == wp.vec3d else halo_kernels.scatter_vec3
                wp.launch(kernel, len(rows), inputs=[self._device_rows[("receive", source)], buffer, 3 * k],
                          outputs=[array], device=device)

        self._swap(pack, unpack, 3 * len(arrays))

    def _swap(self, pack, unpack, width: int) -> None:
        """Rows to every neighbour and from every neighbour: ``pack(dest, rows, buffer)`` fills
        a (rows, width) float64 device buffer, ``unpack(source, rows, buffer)`` writes one out;
        the buffers staged on the host on a GPU (neither MPI wheel is CUDA-aware)."""
        if not self._neighbours:
            return
        device = self.sim.device
        requests, incoming = [], {}
        for source, rows in self._receive.items():
            incoming[source] = self._buffer("receive", source, len(rows), width)
            requests.append(self.comm.Irecv(incoming[source][1].numpy(), source=source, tag=EXCHANGE_TAG))
        for dest, rows in self._send.items():
            on_device, on_host = self._buffer("send", dest, len(rows), width)
            pack(dest, rows, on_device)
            if on_device is not on_host:
                wp.copy(on_host, on_device)
            wp.synchronize_device(device)
            requests.append(self.comm.Isend(on_host.numpy(), dest=dest, tag=EXCHANGE_TAG))
        for request in requests:
            request.Wait()
        for source, rows in self._receive.items():
            on_device, on_host = incoming[source]
            if on_device is not on_host:
                wp.copy(on_device, on_host)
            unpack(source, rows, on_device)

    def _buffer(self, direction: str, rank: int, rows: int, width: int):
        """(device buffer, host buffer) of one neighbour's rows, both Warp arrays (the same one on
        the CPU, whose ``numpy()`` MPI reads and writes in place); kept between exchanges."""
        key = (direction, rank, rows, width)
        if key not in self._buffers:
            device = self.sim.device
            on_device = wp.zeros((rows, width), dtype=wp.float64, device=device)
            on_host = on_device if device.is_cpu else wp.zeros((rows, width), dtype=wp.float64, device="cpu",
                                                               pinned=True)
            self._buffers[key] = (on_device, on_host)
        return self._buffers[key]

    # ------------------------------------------------------------------ walls and outputs

    def set_wall_motion(self, wall: int, velocity=(0.0, 0.0, 0.0), angular_velocity=(0.0, 0.0, 0.0)) -> None:
        """``Simulation.set_wall_motion`` on this rank (every rank calls it alike: the walls are
        whole on every rank)."""
        self.sim.set_wall_motion(wall, velocity, angular_velocity)

    def totals(self) -> dict:
        """Kinetic energy (J: ``kinetic``, its ``translational`` and ``rotational`` parts) and
        contacts of all the grains, by their owners, the same on every rank: ``contacts`` (each
        pair counted once, wall contacts once), ``grains``."""
        state, rows = self.sim.state, self.owned_rows
        radius = state.radius.numpy()[rows].astype(np.float64)
        density = np.array([m.density for m in self.sim.model.materials])[state.material.numpy()[rows]]
        mass = density * 4.0 / 3.0 * np.pi * radius**3
        velocity = state.velocity.numpy()[rows]
        spin = state.angular_velocity.numpy()[rows]
        translational = 0.5 * float(np.sum(mass * np.sum(velocity**2, axis=1)))
        rotational = 0.5 * float(np.sum(0.4 * mass * radius**2 * np.sum(spin**2, axis=1)))
        # a pair counts on the rank owning its lower id (its spring's row), a wall contact on the grain's
        pairs, _ = self.global_contacts()
        contacts = int(np.count_nonzero(np.isin(pairs[:, 0], self.global_rows[rows]))) if len(pairs) else 0
        values = np.array([translational, rotational, float(contacts), float(len(rows))])
        self._allreduce(values, "sum")
        if self.size > 1:
            self.comm.Bcast(values, root=0)  # rank 0's sums on every rank, bit for bit: decisions agree
        return dict(kinetic=float(values[0] + values[1]), translational=float(values[0]), rotational=float(values[1]),
                    contacts=int(round(values[2])), grains=int(round(values[3])))


    def owned_state(self) -> dict[str, np.ndarray]:
        """This rank's own grains: global ids and their state (host copies)."""
        state = self.sim.state
        rows = self.owned_rows
        return dict(ids=self.global_rows[rows], position=state.position.numpy()[rows],
                    velocity=state.velocity.numpy()[rows], angular_velocity=state.angular_velocity.numpy()[rows])

    def gather_state(self) -> dict[str, np.ndarray] | None:
        """Every rank's own grains, in global id order, on rank 0 (None on the others)."""
        mine = self.owned_state()
        if self.size == 1:
            return mine
        parts = self.comm.gather(mine, root=0)
        if self.rank != 0:
            return None
        merged = {key: np.concatenate([p[key] for p in parts]) for key in mine}
        order = np.argsort(merged["ids"], kind="stable")
        return {key: value[order] for key, value in merged.items()}


def ghost_rows(decomposition: SlabDecomposition, rank: int, positions: np.ndarray) -> dict[int, np.ndarray]:
    """The rows of ``rank``'s grains at ``positions`` (its own, (N, 3) m) that each neighbour
    holds as ghosts, ascending (``send_plan``'s rows, each once: on a periodic axis of two ranks
    a grain may come across both faces; the periodic kernels find its image, so no shift is sent)."""
    return {dest: np.unique(np.concatenate([rows for rows, _ in entries] + [np.zeros(0, np.int64)]))
            for dest, entries in send_plan(decomposition, rank, positions).items()}


def id_checksum(ids: np.ndarray) -> int:
    """The sum of the ids' low 32 bits, mod 2^64 (as an MPI sum of uint64 wraps): summed over
    the ranks it tells a grain lost or owned twice at any count of 64-bit ids (a sum of the ids
    themselves would overflow int64 past ~4e9 grains)."""
    low = np.asarray(ids, dtype=np.int64).astype(np.uint64) & np.uint64(0xFFFFFFFF)
    return int(low.sum(dtype=np.uint64)) if len(low) else 0


def expected_id_checksum(n: int) -> int:
    """``id_checksum`` of the ids 0 ... n-1, exactly (Python integers), mod 2^64."""
    block = 1 << 32
    full, rest = divmod(int(n), block)
    return (full * (block * (block - 1) // 2) + rest * (rest - 1) // 2) % (1 << 64)


def contact_counts(ids: np.ndarray, pairs: np.ndarray) -> np.ndarray:
    """How many of ``pairs`` (K, 2: global ids, a wall's key < 0 second) each grain of ``ids``
    takes part in, (N,) int64."""
    ends = np.sort(np.concatenate([pairs[:, 0], pairs[pairs[:, 1] >= 0, 1]])) if len(pairs) else np.zeros(0)
    return np.searchsorted(ends, ids, side="right") - np.searchsorted(ends, ids)


def _keep_particles(builder, grains: dict, rows: np.ndarray) -> None:
    """The builder's particles replaced by ``rows`` of ``grains`` (in that order), in runs of one
    material each so that the local ids keep the global order."""
    builder.clear_particles()
    names = list(builder.materials)
    start = 0
    while start < len(rows):
        material = grains["material"][rows[start]]
        end = start
        while end < len(rows) and grains["material"][rows[end]] == material:
            end += 1
        run = rows[start:end]
        builder.add_particles(names[material], grains["radius"][run], grains["position"][run],
                              velocities=grains["velocity"][run], angular_velocities=grains["angular_velocity"][run],
                              orientations=grains["orientation"][run])
        start = end
