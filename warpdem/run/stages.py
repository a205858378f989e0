"""Stages of a run: each begins from the state the previous one left and decides when it ends.

    Settle(relative_kinetic_energy_below=1e-3, max_duration=2.0)   # the drum at rest until the bed is still
    Rotate(revolutions=2)                                          # the drum turns at its speed
    RunFor(duration=0.5)                                           # walls keep their motion (a plain scene)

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
    name: str = "rotate"
    kind = "rotate"

    def __post_init__(self):
        if (self.revolutions is None) == (self.duration is None):
            raise SceneError("give revolutions or duration (s), one of the two", key="revolutions")
        if self.revolutions is not None:
            self.revolutions = validate.positive(self.revolutions, "revolutions", "turns")
        else:
            self.duration = validate.positive(self.duration, "duration", "s")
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

    def end_step(self, run) -> int:
        return run.stage_start_step + run.sim.steps_for(self.seconds(run.drum.spec.angular_speed))

    def longest_seconds(self, run) -> float:
        return self.seconds(run.drum.spec.angular_speed)

    def describe(self) -> dict:
        return dict(super().describe(), revolutions=self.revolutions, duration=self.duration)


@dataclass
class RunFor(Stage):
    """``duration`` (s) of simulated time with the walls as they move (what a plain scene does)."""

    duration: float = 0.0
    name: str = "run"
    kind = "run"

    def __post_init__(self):
        self.duration = validate.positive(self.duration, "duration", "s")
        self.name = validate.string(self.name, "name")

    def end_step(self, run) -> int:
        return run.stage_start_step + run.sim.steps_for(self.duration)

    def longest_seconds(self, run) -> float:
        return self.duration

    def describe(self) -> dict:
        return dict(super().describe(), duration=self.duration)


STAGE_TYPES = {"settle": Settle, "rotate": Rotate, "run": RunFor}
"""Stage classes by their scene-file ``type``."""
