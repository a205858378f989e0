"""The writer of a run with inflows and outflows: the books (mass.csv), the exits and the
residence time distribution.

    FlowBooks(every=0.05)   mass.csv (a row per trigger: counts and kg fed, discharged, inside,
                            waiting, feed and discharge rates), exits.csv (a row per grain
                            removed: id, class, mass, entry and exit time, residence time,
                            outlet, position, velocity), inside.csv (id and entry time of each
                            fed grain inside now: the RTD's censored grains), rtd.json (the mean
                            of the exits, and counting the grains inside:
                            ``warpdem.analysis.kiln.cohort_residence``), rtd.csv and rtd.png /
                            mass.png at the end

Each row checks the books (``warpdem.engine.flows.Flows.books``): a mismatch stops the run.
"""

from __future__ import annotations

import csv
import io
import math

import numpy as np

from warpdem.analysis.kiln import cohort_residence
from warpdem.engine.flows import EXIT_COLUMNS
from warpdem.io.files import write_atomic, write_json
from warpdem.run.writers import Writer

MASS_COLUMNS = ("time", "step", "initial", "inserted", "removed", "inside", "waiting", "initial_kg", "inserted_kg",
                "removed_kg", "inside_kg", "feed_rate_kg_s", "discharge_rate_kg_s", "stage")


class FlowBooks(Writer):
    unit = "mass rows"
    keeps_bad_state = True

    def __init__(self, every: float | None = None, every_steps: int | None = None):
        super().__init__(every=every, every_steps=every_steps, at_stage_end=True)
        self.rows: list[dict] = []

    def default_period(self, run) -> int:
        return run.check_steps

    def start(self, run) -> None:
        self.write(run)

    def resume(self, run, progress: dict) -> None:
        self.rows = list(progress["rows"])

    def write(self, run) -> None:
        sim = run.sim
        if sim.flows is None or self.rows and self.rows[-1]["step"] == sim.step_count:
            return
        books = sim.flows.books(sim)
        row = dict(time=sim.time, step=sim.step_count, **books, feed_rate_kg_s=0.0, discharge_rate_kg_s=0.0,
                   stage=run.stage_name)
        if self.rows and row["time"] > self.rows[-1]["time"]:
            span = row["time"] - self.rows[-1]["time"]
            row["feed_rate_kg_s"] = (row["inserted_kg"] - self.rows[-1]["inserted_kg"]) / span
            row["discharge_rate_kg_s"] = (row["removed_kg"] - self.rows[-1]["removed_kg"]) / span
        self.rows.append(row)

    def stage_end(self, run, stage) -> None:
        self._write_files(run)

    def progress(self) -> dict:
        return dict(rows=self.rows)

    def finish(self, run, complete: bool) -> None:
        self._write_files(run)
        if complete:
            self._plots(run)

    def _write_files(self, run) -> None:
        flows = run.sim.flows
        if flows is None:
            return
        write_atomic(run.out_dir / "mass.csv", _csv(MASS_COLUMNS, [[r[c] for c in MASS_COLUMNS] for r in self.rows]))
        exits = [list(e[:5]) + [e[4] - e[3]] + list(e[5:]) for e in flows.exits]
        columns = EXIT_COLUMNS[:5] + ("residence_time",) + EXIT_COLUMNS[5:]
        write_atomic(run.out_dir / "exits.csv", _csv(columns, exits))
        inside = sorted(flows.entry_time.items())
        write_atomic(run.out_dir / "inside.csv", _csv(("id", "entry_time"), [[g, t] for g, t in inside]))
        rtd = residence_times(flows)
        summary = rtd.summary()
        # the fed grains still inside counted too (censored at now: warpdem.analysis.kiln.cohort_residence)
        _, entry, exit_time = flows.fed_grains()
        summary["counting_grains_inside"] = cohort_residence(entry, exit_time, run.sim.time)
        write_json(run.out_dir / "rtd.json", summary)
        write_atomic(run.out_dir / "rtd.csv", _csv(("t_low", "t_high", "count", "E"), rtd.histogram()))

    def summary(self) -> dict:
        if not self.rows:
            return {}
        last = self.rows[-1]
        return dict(flows={k: last[k] for k in MASS_COLUMNS if k not in ("stage",)})

    def _plots(self, run) -> None:
        from warpdem.io.plots import plot_mass, plot_rtd

        if self.rows:
            plot_mass(self.rows, run.out_dir / "mass.png")
        rtd = residence_times(run.sim.flows)
        if rtd.count:
            plot_rtd(rtd, run.out_dir / "rtd.png")


class ResidenceTimes:
    """Residence times of the grains fed in and discharged (entry and exit times known)."""

    def __init__(self, times: np.ndarray, classes: np.ndarray, class_names: list[str]):
        self.times, self.classes, self.class_names = times, classes, class_names
        self.count = len(times)

    def summary(self) -> dict:
        out = dict(count=self.count)
        if self.count:
            mean = float(self.times.mean())
            variance = float(self.times.var())
            out.update(mean=mean, variance=variance, dimensionless_variance=variance / mean**2 if mean > 0 else math.nan,
                       min=float(self.times.min()), max=float(self.times.max()))
            per_class = {}
            for c in np.unique(self.classes):
                t = self.times[self.classes == c]
                per_class[self.class_names[int(c)] or f"class {int(c)}"] = dict(count=int(len(t)), mean=float(t.mean()),
                                                                                variance=float(t.var()))
            out["per_class"] = per_class
        return out

    def histogram(self, bins: int = 40) -> list:
        """(t_low, t_high, count, E(t) 1/s) rows: E integrates to 1."""
        if not self.count:
            return []
        counts, edges = np.histogram(self.times, bins=bins)
        width = np.diff(edges)
        e = counts / (self.count * width)
        return [[float(edges[k]), float(edges[k + 1]), int(counts[k]), float(e[k])] for k in range(len(counts))]


def residence_times(flows) -> ResidenceTimes:
    rows = [e for e in flows.exits if np.isfinite(e[3])]
    times = np.array([e[4] - e[3] for e in rows], dtype=np.float64)
    classes = np.array([e[1] for e in rows], dtype=np.int64)
    return ResidenceTimes(times, classes, [c.name for c in flows.classes])


def _csv(columns, rows) -> bytes:
    text = io.StringIO()
    writer = csv.writer(text, lineterminator="\n")
    writer.writerow(columns)
    for row in rows:
        writer.writerow([repr(v) if isinstance(v, float) else v for v in row])
    return text.getvalue().encode()
