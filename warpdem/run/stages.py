"""Stages of a run: each begins from the state the previous one left and decides when it ends.

    Settle(relative_kinetic_energy_below=1e-3, max_duration=2.0)   # the drum at rest until the bed is still
    Rotate(revolutions=2)                                          # the drum turns at its speed
    RunFor(duration=0.5)                                           # walls keep their motion (a plain scene)
    Steady(window=2.0, tolerance=0.03)                             # a kiln turns until its hold-up is steady

A stage is asked ``begin`` once (not again when a run resumes inside it), ``end_step`` (a fixed
last step, or None), and at every check of the run ``finished`` with the totals of that step. A
new stage (a feed of grains, a ramp of the drum's speed) subclasses :class:`Stage`. Their
settings are checked here, so that a script and a scene file refuse the same values with the
same messages (the file adds its ``stages[K].`` prefix to the key).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from warpdem.errors import SceneError, SimulationError
from warpdem.scene import validate


class Stage:
    kind = "stage"
    name: str

    def begin(self, run) -> None:
        """The stage starts (the run's ``stage_start_*`` are set): put the walls in motion."""

    def end_step(self, run) -> int | None:
        """The step at which the stage ends, when it is fixed."""
        return None

    def finished(self, run, kinetic_total: float) -> bool:
        """At a check of the run: True when the stage is done (it may stop the run instead)."""
        return run.sim.step_count >= self.end_step(run)

    def longest_seconds(self, run) -> float | None:
        """The longest simulated time this stage can take, s (``max_duration`` for a settle
        stage); None when it cannot be told in advance (the run's step limit then leaves it out)."""
        return None

    def describe(self) -> dict:
        return dict(type=self.kind, name=self.name)


def start_stage(run, stage: Stage) -> int | None:
    """The stage under way on ``run`` (a Run or a RanksRun): begun once (its start time, step and
    peak set, its walls put in motion), a resumed one left as it was; the step it ends at, when
    fixed."""
    if not run.stage_started:
        run.stage_started = True
        run.stage_start_time, run.stage_start_step, run.stage_peak = run.sim.time, run.sim.step_count, 0.0
        stage.begin(run)
    return stage.end_step(run)


@dataclass
class Settle(Stage):
    """The drum (and its turning end caps) at rest until the total kinetic energy is below a
    threshold, absolute (J) or relative to the stage's peak so far, after ``min_duration`` (s);
    past ``max_duration`` (s) the run stops with a message and a checkpoint to go on from."""

    kinetic_energy_below: float | None = None
    relative_kinetic_energy_below: float | None = None
    max_duration: float = 10.0
    min_duration: float = 0.0
    name: str = "settle"
    kind = "settle"

    def __post_init__(self):
        given = [k for k in ("kinetic_energy_below", "relative_kinetic_energy_below") if getattr(self, k) is not None]
        if len(given) != 1:
            raise SceneError("give one threshold: kinetic_energy_below (J) or relative_kinetic_energy_below "
                             "(fraction of the stage's peak)", key="kinetic_energy_below")
        if self.kinetic_energy_below is not None:
            self.kinetic_energy_below = validate.positive(self.kinetic_energy_below, "kinetic_energy_below", "J")
        else:
            self.relative_kinetic_energy_below = validate.number(
                self.relative_kinetic_energy_below, "relative_kinetic_energy_below", low=0.0, high=1.0,
                low_open=True, high_open=True, allowed="a fraction in (0, 1) of the stage's peak kinetic energy")
        self.max_duration = validate.positive(self.max_duration, "max_duration", "s")
        self.min_duration = validate.non_negative(self.min_duration, "min_duration", "s")
        if self.min_duration > self.max_duration:
            raise SceneError(f"min_duration ({self.min_duration:g} s) is longer than max_duration "
                             f"({self.max_duration:g} s)", key="min_duration")
        self.name = validate.string(self.name, "name")

    def threshold(self, peak: float) -> float:
        """The kinetic energy (J) below which the bed counts as settled, given the stage's peak (J)."""
        if self.kinetic_energy_below is not None:
            return self.kinetic_energy_below
        return self.relative_kinetic_energy_below * peak

    def begin(self, run) -> None:
        run.turn_drum(False)

    def longest_seconds(self, run) -> float:
        return self.max_duration

    def finished(self, run, kinetic_total: float) -> bool:
        elapsed = run.sim.time - run.stage_start_time
        threshold = self.threshold(run.stage_peak)
        if elapsed >= self.min_duration and kinetic_total < threshold:
            return True
        if elapsed >= self.max_duration:
            latest = run.stop_with_checkpoint()
            raise SimulationError(
                f"stage '{self.name}' did not settle: the kinetic energy is {kinetic_total:.3g} J after "
                f"max_duration = {self.max_duration:g} s, above the threshold {threshold:.3g} J. Outputs so far are "
                f"in {run.out_dir}; to go on: warpdem resume {latest} --set "
                f"stages.{run.stage_index}.max_duration=<longer>")
        return False

    def describe(self) -> dict:
        return dict(super().describe(), kinetic_energy_below=self.kinetic_energy_below,
                    relative_kinetic_energy_below=self.relative_kinetic_energy_below,
                    min_duration=self.min_duration, max_duration=self.max_duration)


@dataclass
class Rotate(Stage):
    """The drum turns at its angular speed (``DrumSpec.angular_speed``) for ``revolutions`` or
    ``duration`` (s)."""

    revolutions: float | None = None
    duration: float | None = None
    feed_rate: dict | None = None
    """{inflow name: rate}: the inflows' new rates from this stage on (a step change in feed)."""
    name: str = "rotate"
    kind = "rotate"

    def __post_init__(self):
        if (self.revolutions is None) == (self.duration is None):
            raise SceneError("give revolutions or duration (s), one of the two", key="revolutions")
        if self.revolutions is not None:
            self.revolutions = validate.positive(self.revolutions, "revolutions", "turns")
        else:
            self.duration = validate.positive(self.duration, "duration", "s")
        self.feed_rate = _checked_feed_rate(self.feed_rate)
        self.name = validate.string(self.name, "name")

    def seconds(self, angular_speed: float) -> float:
        if self.duration is not None:
            return self.duration
        if angular_speed == 0.0:
            raise SceneError("a rotate stage by revolutions needs a turning drum (rpm or froude > 0)",
                             key="revolutions")
        return self.revolutions * 2.0 * math.pi / abs(angular_speed)

    def begin(self, run) -> None:
        run.turn_drum(True)
        apply_feed_rate(run, self.feed_rate)

    def end_step(self, run) -> int:
        return run.stage_start_step + run.sim.steps_for(self.seconds(run.drum.spec.angular_speed))

    def longest_seconds(self, run) -> float:
        return self.seconds(run.drum.spec.angular_speed)

    def describe(self) -> dict:
        return dict(super().describe(), revolutions=self.revolutions, duration=self.duration,
                    feed_rate=self.feed_rate)


def _checked_feed_rate(value, key: str = "feed_rate") -> dict | None:
    """A stage's ``feed_rate``: {inflow name: rate in the inflow's own unit (kg/s or grains/s)}."""
    if value is None:
        return None
    if not isinstance(value, dict) or not value:
        raise SceneError("must be a table of inflow names and rates, e.g. { feed = 0.02 } (kg/s for an inflow given "
                         "by mass_rate, grains/s for one given by number_rate)", key=key)
    return {validate.string(name, key): validate.number(rate, f"{key}.{name}", low=0.0, low_open=True,
                                                        allowed="a rate > 0") for name, rate in value.items()}


def apply_feed_rate(run, rates: dict | None) -> None:
    """From now on, the named inflows feed at these rates (a step change in feed)."""
    if not rates:
        return
    flows = run.sim.flows
    by_name = {inflow.name: inflow for inflow in flows.inflows} if flows is not None else {}
    for name, rate in rates.items():
        inflow = by_name.get(name)
        if inflow is None:
            raise SceneError(f"{name!r} is no inflow of this scene (it has {', '.join(map(repr, by_name)) or 'none'})",
                             key="feed_rate")
        if inflow.number_rate is not None:
            inflow.set_rate(number_rate=rate)
        else:
            inflow.set_rate(mass_rate=rate)


@dataclass
class Steady(Stage):
    """The drum turns until the kiln's hold-up is steady: over the last ``window`` s, every mass
    row (``FlowBooks``) within ``tolerance`` (a fraction) of their mean, and the means of the
    window's two halves within a third of it (a hold-up still creeping up by a grain a row passes
    the first test but not the second), after ``min_duration`` (s); past ``max_duration`` (s)
    the run stops with a message and a checkpoint to go on from. ``feed_rate`` changes the
    inflows' rates as it begins."""

    window: float = 2.0
    tolerance: float = 0.03
    min_duration: float = 0.0
    max_duration: float = 60.0
    feed_rate: dict | None = None
    name: str = "steady"
    kind = "steady"

    def __post_init__(self):
        self.window = validate.positive(self.window, "window", "s")
        self.tolerance = validate.number(self.tolerance, "tolerance", low=0.0, high=1.0, low_open=True,
                                         allowed="a fraction in (0, 1)")
        self.min_duration = validate.non_negative(self.min_duration, "min_duration", "s")
        self.max_duration = validate.positive(self.max_duration, "max_duration", "s")
        if max(self.min_duration, self.window) > self.max_duration:
            raise SceneError(f"max_duration ({self.max_duration:g} s) is shorter than the window or min_duration",
                             key="max_duration")
        self.feed_rate = _checked_feed_rate(self.feed_rate)
        self.name = validate.string(self.name, "name")

    def begin(self, run) -> None:
        run.turn_drum(True)
        apply_feed_rate(run, self.feed_rate)

    def longest_seconds(self, run) -> float:
        return self.max_duration

    def spread(self, run) -> float | None:
        """How far the hold-up is from steady over the last window, relative: its largest deviation
        from the window's mean, or three times the drift between the window's halves, the larger
        (None: the stage is younger than its window, or the window holds fewer than 4 rows)."""
        from warpdem.run.flow_writers import FlowBooks

        books = next((w for w in run.writers if isinstance(w, FlowBooks)), None)
        if books is None:
            raise SimulationError(f"stage '{self.name}' waits for a steady hold-up, and this run keeps no books (a "
                                  "FlowBooks writer, which a scene with inflows or outflows has)")
        now = run.sim.time
        if now - run.stage_start_time < self.window - 1e-12:
            return None
        rows = [r["inside_kg"] for r in books.rows if r["time"] >= now - self.window - 1e-12 and
                r["time"] >= run.stage_start_time - 1e-12]
        if len(rows) < 4:
            return None
        mean = sum(rows) / len(rows)
        if mean <= 0:
            return 0.0
        half = len(rows) // 2
        drift = abs(sum(rows[half:]) / (len(rows) - half) - sum(rows[:half]) / half) / mean
        return max(max(abs(r - mean) for r in rows) / mean, 3.0 * drift)

    def finished(self, run, kinetic_total: float) -> bool:
        elapsed = run.sim.time - run.stage_start_time
        spread = self.spread(run)
        if elapsed >= self.min_duration and spread is not None and spread <= self.tolerance:
            return True
        if elapsed >= self.max_duration:
            latest = run.stop_with_checkpoint()
            found = "too few mass rows in its window (one per output_interval)" if spread is None else \
                f"it varied by {100 * spread:.3g} % over the last {self.window:g} s"
            raise SimulationError(
                f"stage '{self.name}' found no steady hold-up: {found} after max_duration = {self.max_duration:g} s "
                f"(tolerance {100 * self.tolerance:g} %). "
                f"Outputs so far are in {run.out_dir}; to go on: warpdem resume {latest} --set "
                f"stages.{run.stage_index}.max_duration=<longer>")
        return False

    def describe(self) -> dict:
        return dict(super().describe(), window=self.window, tolerance=self.tolerance, min_duration=self.min_duration,
                    max_duration=self.max_duration, feed_rate=self.feed_rate)


@dataclass
class RunFor(Stage):
    """``duration`` (s) of simulated time with the walls as they move (what a plain scene does)."""

    duration: float = 0.0
    feed_rate: dict | None = None
    name: str = "run"
    kind = "run"

    def __post_init__(self):
        self.duration = validate.positive(self.duration, "duration", "s")
        self.feed_rate = _checked_feed_rate(self.feed_rate)
        self.name = validate.string(self.name, "name")

    def begin(self, run) -> None:
        apply_feed_rate(run, self.feed_rate)

    def end_step(self, run) -> int:
        return run.stage_start_step + run.sim.steps_for(self.duration)

    def longest_seconds(self, run) -> float:
        return self.duration

    def describe(self) -> dict:
        return dict(super().describe(), duration=self.duration, feed_rate=self.feed_rate)


STAGE_TYPES = {"settle": Settle, "rotate": Rotate, "run": RunFor, "steady": Steady}
"""Stage classes by their scene-file ``type``."""
