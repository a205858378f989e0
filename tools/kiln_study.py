"""A rotary kiln at steady state against the models: hold-up, bed depth h(z) (Saeman), mean
residence time (Little's law, Sullivan), for a sweep over speed, slope, feed rate and dam.

    python tools/kiln_study.py [scenes/rotary_kiln.toml] [--point rpm=40,inclination=5,mass_rate=0.07]
        [--point ...] [--duration 12] [--entered 1.0] [--set KEY=VALUE ...] [--device cpu] [--out DIR] [--quick]

Each point runs the scene (its settle stage, its steady stage: the kiln turns until its hold-up
is steady, then its rotate stage for ``--duration`` s at steady state) with the point's drum.rpm,
drum.inclination, inflows.0.mass_rate and drum.dam_height. During the rotate stage it samples,
every ``--every`` s: the hold-up, the bed depth profile h(z)
(``warpdem.analysis.kiln.bed_depth_profile``), the dynamic angle of repose of the bed's middle
third along the axis (``warpdem.analysis.surface``; also in each third: ``angle_by_third``),
the filling degree A(z) / (pi R^2) and the bed's mean axial velocity per bin (``along_kiln``
in the JSON). Then:

* Little's law: the mean residence time of the grains that entered in the first ``--entered``
  fraction of the rotate stage (all of it by default), followed to its end, those still inside
  counted (``warpdem.analysis.kiln.cohort_residence``: censored grains by Kaplan-Meier, the
  last exits' tail taken as exponential; the mean of the exits alone and the lower bound
  beside it), against the mean hold-up / feed rate of the stage; where the slow grains are at the end
  (``lingering``: the cohort's and the initial bed's grains still inside, by position);
* how the bed turns (``bed_motion``): the Froude number, the grains' speed along the drum's
  rotation over the drum's by layer from the wall, the angular speed of those moving with it:
  Saeman's model takes a rolling bed whose lower part turns with the drum;
* Saeman: dh/dz integrated from the measured outlet depth h(0) with the measured angle, its
  h(z) against the measured one away from both ends (the middle of the kiln: ``--ends`` grain
  diameters cut at each end), and its hold-up against the measured one;
* Sullivan's mean residence time with the measured angle, against the measured one.

Writes kiln_study.json (every number), kiln_study.md (the table), profiles.png (h(z) measured
and modelled at each point), holdup.png (hold-up over time at each point) into --out.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import numpy as np

from warpdem.analysis.kiln import bed_depth_profile, bed_turning, cohort_residence, normal_depth, saeman_profile, \
    segment_area, sullivan_minutes
from warpdem.analysis.surface import surface_angle
from warpdem.engine.device import describe_device
from warpdem.io.files import write_atomic, write_json
from warpdem.io.plots import pyplot, save_figure
from warpdem.run.runner import Run
from warpdem.run.scene_runs import _simulation, scene_writers
from warpdem.run.writers import Writer
from warpdem.scene.file import load_scene

DEFAULT_SCENE = Path(__file__).resolve().parents[1] / "scenes" / "rotary_kiln.toml"
KEYS = {"rpm": "drum.rpm", "inclination": "drum.inclination", "mass_rate": "inflows.0.mass_rate",
        "dam_height": "drum.dam_height"}
SOLID_FRACTION = 0.6
"""phi of the bed (the scene's packing_fraction default): h(z) and the model's q take the same."""


class Sampler(Writer):
    """Samples the bed during the rotate stage: hold-up, h(z), filling degree, axial bed velocity
    per axial bin, the dynamic angle in the kiln's three thirds."""

    def __init__(self, every: float, bins: int):
        super().__init__(every=every)
        self.bins = bins
        self.samples: list[dict] = []
        self.holdup: list[tuple] = []

    def write(self, run) -> None:
        sim = run.sim
        books = sim.flows.books(sim)
        self.holdup.append((sim.time, books["inside_kg"], books["inside"]))
        if run.stage_name != "rotate":
            return
        spec = sim.model.drum.spec
        state = run.host_state()
        profile = bed_depth_profile(state["position"], state["radius"], spec.center, spec.axis, spec.radius,
                                    spec.length, self.bins, SOLID_FRACTION)
        z = profile["z"]
        middle = (z > spec.length / 3) & (z < 2 * spec.length / 3)
        along = (state["position"] - spec.center) @ spec.axis
        angles = []
        for k in range(3):  # discharge third, middle, feed third
            third = np.abs(along - (1 - k) * spec.length / 3) < spec.length / 6
            try:
                angles.append(abs(surface_angle(state["position"][third], state["radius"][third], spec.axis,
                                                sim.model.gravity, spec.center)["angle"]))
            except ValueError:
                angles.append(math.nan)
        # axial velocity of the bed towards the discharge end, per bin (mean over its grains)
        zg = 0.5 * spec.length - along
        bin_of = np.clip(np.digitize(zg, profile["edges"]) - 1, 0, self.bins - 1)
        towards = state["velocity"] @ spec.axis
        counts = np.bincount(bin_of, minlength=self.bins)
        speed = np.bincount(bin_of, weights=towards, minlength=self.bins) / np.maximum(counts, 1)
        filling = profile["area"] / (math.pi * spec.radius**2)
        self.samples.append(dict(time=sim.time, h=profile["h"], z=z, middle=middle, angle=angles[1],
                                 angles=angles, filling=filling, axial_speed=speed, inside_kg=books["inside_kg"],
                                 inserted_kg=books["inserted_kg"]))


def run_point(scene_path: Path, point: dict, duration: float, entered: float, every: float, bins: int, device,
              out: Path, log, extra=()) -> dict:
    overrides = [f"{KEYS[k]}={v}" for k, v in point.items()] + [f"stages.2.duration={duration}", *extra]
    scene = load_scene(scene_path, overrides=overrides)
    sim = _simulation(scene, device)
    spec = sim.model.drum.spec
    sampler = Sampler(every, bins)
    run = Run(sim, scene.stages, [*scene_writers(scene), sampler], check_every=scene.settings.output_interval,
              title="kiln", scene=scene, progress=False)
    started = time.perf_counter()
    run.execute(out)
    wall = time.perf_counter() - started
    flows = sim.flows
    inflow = sim.model.inflows[0]
    mass_rate = inflow.mass_rate
    rho = sim.model.materials[sim.model.material_names.index(spec.species[0].material)].density
    n = abs(spec.angular_speed) / (2.0 * math.pi)
    beta = math.radians(float(point.get("inclination", 0.0)) or _scene_inclination(scene))
    samples = sampler.samples
    # the feed the chute passed over the span (grains that wait for room enter later: at a saturated
    # chute it falls short of the inflow's rate, and Little's law holds for what entered)
    span = samples[-1]["time"] - samples[0]["time"]
    fed_rate = (samples[-1]["inserted_kg"] - samples[0]["inserted_kg"]) / span if span > 0 else mass_rate
    q = fed_rate / (rho * SOLID_FRACTION)
    h = np.mean([s["h"] for s in samples], axis=0)
    z = samples[0]["z"]
    theta_deg = float(np.nanmean([s["angle"] for s in samples]))
    theta = math.radians(theta_deg)
    holdup_kg = float(np.mean([s["inside_kg"] for s in samples]))
    holdup_spread = float(np.std([s["inside_kg"] for s in samples]))
    # Saeman from the outlet: h(0) extrapolated from the first bin (the bin's centre is dz/2 in)
    h0 = float(h[0])
    cut = 3 * max(s.diameter for s in spec.species)
    inner = (z > cut) & (z < spec.length - cut)

    def saeman(turns_per_second):
        """Saeman's h(z) at the bins, hold-up (kg), depth deviations of the inner bins."""
        zm, hm = saeman_profile(q, turns_per_second, spec.radius, theta, beta, h0, spec.length)
        at_bins = np.interp(z, zm, hm)
        holdup = rho * SOLID_FRACTION * float(np.trapezoid(segment_area(hm, spec.radius), zm))
        return at_bins, holdup, (h[inner] - at_bins[inner]) / at_bins[inner]

    model_h, model_holdup, deviation = saeman(n)
    # Little's law: the grains that entered early in the steady span, followed to its end; those
    # still inside then counted (censored, the tail past the last age all were watched to taken
    # as exponential: warpdem.analysis.kiln.cohort_residence), not dropped
    steady_start = samples[0]["time"]
    end = sim.time
    cutoff = steady_start + entered * (end - steady_start)
    ids, entry, exit_time = flows.fed_grains(steady_start, cutoff)
    left = np.isfinite(exit_time)
    residence = exit_time[left] - entry[left]
    still_inside = int((~left).sum())
    cohort = cohort_residence(entry, exit_time, end)
    tau_rtd = cohort["mean"]
    lingering = _lingering(sim, spec, ids[~left], flows)
    bed_motion = _bed_motion(sim, spec)
    # A diagnostic, not a fit: Saeman's transport term takes the bed's lower part turning with the
    # drum at n; with n the bed's measured turning rate instead (bed_motion's turning_with_drum
    # at the end of the run), how much of the gap that rate explains.
    n_bed = n * bed_motion["turning_with_drum"]
    # (no grain moving with the drum: no rate, nothing to report)
    bed_h, bed_holdup, bed_deviation = saeman(n_bed) if n_bed > 0 else (np.full_like(z, math.nan), math.nan,
                                                                         np.empty(0))
    saeman_bed_turning = dict(turns_per_second=n_bed, holdup_kg=bed_holdup, h=bed_h.tolist(),
                              max_depth_deviation=float(np.max(np.abs(bed_deviation))) if bed_deviation.size else math.nan,
                              mean_depth_deviation=float(np.mean(bed_deviation)) if bed_deviation.size else math.nan)
    tau_little = holdup_kg / fed_rate
    tau_sullivan = 60.0 * sullivan_minutes(spec.length, 2 * spec.radius, theta_deg, math.degrees(beta),
                                           abs(spec.angular_speed) * 60 / (2 * math.pi))
    log(f"  {point}: hold-up {holdup_kg:.4g} kg (Saeman {model_holdup:.4g}), tau RTD {tau_rtd:.3g} s, "
        f"Little {tau_little:.3g} s, Sullivan {tau_sullivan:.3g} s, theta {theta_deg:.3g} deg, wall {wall:.0f} s")
    along_kiln = dict(filling_degree=np.mean([s_["filling"] for s_ in samples], axis=0).tolist(),
                      axial_speed=np.mean([s_["axial_speed"] for s_ in samples], axis=0).tolist(),
                      angle_by_third=np.nanmean([s_["angles"] for s_ in samples], axis=0).tolist())
    return dict(point=point, theta_deg=theta_deg, holdup_kg=holdup_kg, holdup_spread_kg=holdup_spread,
                along_kiln=along_kiln,
                saeman_holdup_kg=model_holdup, h0=h0, normal_depth=normal_depth(q, n, spec.radius, theta, beta),
                z=z.tolist(), h=h.tolist(), saeman_h=model_h.tolist(), inner=inner.tolist(),
                max_depth_deviation=float(np.max(np.abs(deviation))) if deviation.size else math.nan,
                mean_depth_deviation=float(np.mean(deviation)) if deviation.size else math.nan,
                saeman_bed_turning=saeman_bed_turning,
                tau_rtd=tau_rtd, tau_rtd_exits_only=cohort["mean_of_exits"], tau_rtd_lower_bound=cohort["lower_bound"],
                rtd_cohort=cohort, lingering=lingering, tau_little=tau_little, tau_sullivan=tau_sullivan,
                mass_rate=mass_rate, fed_rate=fed_rate, bed_motion=bed_motion,
                little_ratio=tau_rtd / tau_little, sullivan_ratio=tau_rtd / tau_sullivan, rtd_grains=int(left.sum()),
                rtd_still_inside=still_inside, steady_start=steady_start,
                rtd_dimensionless_variance=float(np.var(residence) / cohort["mean_of_exits"]**2) if residence.size
                else math.nan,
                samples=len(samples), holdup_series=sampler.holdup, wall_seconds=wall, steps=sim.step_count,
                particles=sim.particle_count)


def _lingering(sim, spec, cohort_inside: np.ndarray, flows) -> dict:
    """Where the slow grains are at the end: the cohort's grains still inside and the grains of
    the initial bed still inside (no entry time), by axial position from the discharge end and
    distance from the wall (m): what a dead zone would show."""
    state = sim.particle_state()
    ids = state["id"]
    along = (state["position"] - spec.center) @ spec.axis
    z = 0.5 * spec.length - along
    radial = np.linalg.norm(state["position"] - spec.center - np.outer(along, spec.axis), axis=1)
    from_wall = spec.radius - radial
    fed = np.isin(ids, np.fromiter(flows.entry_time.keys(), dtype=np.int64, count=len(flows.entry_time)))
    groups = dict(cohort_still_inside=np.isin(ids, cohort_inside),
                  initial_still_inside=~fed)
    out = {}
    for name, where in groups.items():
        count = int(where.sum())
        out[name] = dict(count=count, share_of_grains_inside=count / max(1, len(ids)))
        if count:
            out[name].update(z_quartiles=np.quantile(z[where], [0.25, 0.5, 0.75]).tolist(),
                             from_wall_quartiles=np.quantile(from_wall[where], [0.25, 0.5, 0.75]).tolist())
    out["all_inside"] = dict(count=len(ids), z_quartiles=np.quantile(z, [0.25, 0.5, 0.75]).tolist(),
                             from_wall_quartiles=np.quantile(from_wall, [0.25, 0.5, 0.75]).tolist())
    return out


def _bed_motion(sim, spec) -> dict:
    """How the bed turns with the drum at the end (``warpdem.analysis.kiln.bed_turning``) and the
    Froude number omega^2 R / g (Saeman's model assumes the rolling regime, Fr below ~1e-2;
    Mellmann 2001, Powder Technol. 118, 251)."""
    state = sim.particle_state()
    turning = bed_turning(state["position"], state["velocity"], state["radius"], spec.center, spec.axis, spec.radius,
                          spec.length, spec.angular_speed)
    g = float(np.linalg.norm(sim.model.gravity))
    return dict(froude=spec.angular_speed**2 * spec.radius / g, **turning)


def _scene_inclination(scene) -> float:
    return float(scene.table["drum"].get("inclination", 0.0))


def parse_point(text: str) -> dict:
    point = {}
    for part in text.split(","):
        key, _, value = part.partition("=")
        if key not in KEYS:
            raise SystemExit(f"--point {text}: {key!r} is none of {', '.join(KEYS)}")
        point[key] = float(value)
    return point


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("scene", nargs="?", default=str(DEFAULT_SCENE))
    parser.add_argument("--point", action="append", default=[], help="rpm=..,inclination=..,mass_rate=..,dam_height=..")
    parser.add_argument("--duration", type=float, default=12.0, help="s of rotation at steady state per point")
    parser.add_argument("--entered", type=float, default=1.0,
                        help="fraction of the steady span (from its start) whose fed grains make the RTD (those "
                             "still inside at its end counted: Kaplan-Meier)")
    parser.add_argument("--every", type=float, default=0.1, help="s between samples")
    parser.add_argument("--bins", type=int, default=10, help="axial bins of h(z)")
    parser.add_argument("--set", action="append", default=[], dest="overrides", metavar="KEY=VALUE",
                        help="scene overrides for every point (a larger kiln, another chute)")
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--out", default="kiln_study")
    parser.add_argument("--quick", action="store_true", help="one short point (a smoke test, not a steady state)")
    args = parser.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    points = [parse_point(p) for p in args.point] or [dict(rpm=40.0, inclination=5.0, mass_rate=0.07)]
    extra = list(args.overrides)
    if args.quick:  # (a smoke test: a loose steady stage, 0.3 s at "steady state")
        points, args.duration = points[:1], 0.3
        extra += ["stages.1.window=0.2", "stages.1.min_duration=0.2", "stages.1.tolerance=0.9", "inflows.0.start=0.05"]

    def log(text):
        print(text, file=sys.stderr, flush=True)

    results = []
    for k, point in enumerate(points):
        log(f"point {k + 1}/{len(points)}: {point}")
        results.append(run_point(Path(args.scene), point, args.duration, args.entered, args.every, args.bins,
                                 args.device, out / f"point-{k + 1}", log, extra))
    device = describe_device(args.device)
    write_json(out / "kiln_study.json", dict(scene=args.scene, device=device, duration=args.duration,
                                             entered=args.entered, results=results))
    rows = ["| point | theta (deg) | hold-up kg (Saeman) | h(z) max dev. | Saeman at the bed's turning: "
            "hold-up kg, h(z) max dev. | tau RTD s (exits only; still inside / "
            "cohort; tail share) | Little s | ratio | Sullivan s | ratio |", "|---|---|---|---|---|---|---|---|---|---|"]
    for r in results:
        c = r["rtd_cohort"]
        rows.append(f"| {r['point']} | {r['theta_deg']:.1f} | {r['holdup_kg']:.4g} ({r['saeman_holdup_kg']:.4g}) | "
                    f"{100 * r['max_depth_deviation']:.0f} % | {r['saeman_bed_turning']['holdup_kg']:.4g}, "
                    f"{100 * r['saeman_bed_turning']['max_depth_deviation']:.0f} % | {r['tau_rtd']:.4g} ({c['mean_of_exits']:.4g}; "
                    f"{c['censored']} / {c['grains']}; {100 * c.get('tail_share', 0.0):.1f} %) | {r['tau_little']:.4g} | "
                    f"{r['little_ratio']:.3f} | {r['tau_sullivan']:.3g} | {r['sullivan_ratio']:.2f} |")
    write_atomic(out / "kiln_study.md", ("\n".join([f"Kiln study on {device}: {args.scene}, {args.duration} s at "
                                                    "steady state per point.", ""] + rows) + "\n")
                 .encode())
    plt = pyplot()
    figure, axes = plt.subplots(figsize=(8, 4.5))
    for k, r in enumerate(results):
        line, = axes.plot(r["z"], np.array(r["h"]) * 1000, "o", label=f"{r['point']} measured")
        axes.plot(r["z"], np.array(r["saeman_h"]) * 1000, "-", color=line.get_color(), label="Saeman")
    axes.set_xlabel("z from the discharge end (m)")
    axes.set_ylabel("bed depth h (mm)")
    axes.legend(fontsize=7)
    figure.tight_layout()
    save_figure(figure, out / "profiles.png")
    figure, axes = plt.subplots(figsize=(8, 4.5))
    for r in results:
        series = np.array(r["holdup_series"])
        axes.plot(series[:, 0], series[:, 1], label=str(r["point"]))
    axes.set_xlabel("time (s)")
    axes.set_ylabel("hold-up (kg)")
    axes.legend(fontsize=7)
    figure.tight_layout()
    save_figure(figure, out / "holdup.png")
    print((out / "kiln_study.md").read_text())
    return 0


if __name__ == "__main__":
    sys.exit(main())
