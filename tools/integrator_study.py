"""Integrator study: gear5, verlet and euler against exact or independent float64 references.

    python tools/integrator_study.py [--out runs/integrator_study] [--quick] [--device cpu]

Cases (x axis: steps per contact time T_c = pi / omega_d of the case's linear contact):

* oscillation: a sphere resting on a plane, released at 1.5x its rest overlap, oscillates
  h(t) = h0 + h0/2 cos(omega t) without leaving the plane (no contact events); error = largest
  |z - z_exact| over 4 periods / amplitude.
* impact: a damped normal impact on a plane (e = 0.5): error = worst over 4 phases of the contact
  within the step of |e_measured - e| / e, and of the contact duration against T_c.
* oblique: an oblique impact in gross sliding (v_t = 2 m/s, v_n = 0.5 m/s, mu = 0.2, e = 0.7): the
  rebound spin against a float64 quadrature of the exact normal force history,
  omega = int mu |F_n(t)| (R - h(t)/2) dt / I (the lever of warpdem's contact point); worst over
  4 phases.
* energy: an undamped, frictionless sphere bouncing between two planes for 50 impacts:
  |E_end - E_0| / E_0, the long-run drift (sampled in free flight).

Orders are fitted where the error lies ten times above the float32 floor (1e-6), i.e. above
1e-5, and the step count is at least 10. Writes integrator_study.csv, integrator_study.png (four log-log panels with the fitted
orders) and integrator_study.md (tables and the conclusion the data support, against the seed's
"Gear is better for small time steps, Verlet for larger"). Progress goes to stderr.
"""

from __future__ import annotations

import argparse
import io
import math
import sys
from pathlib import Path

import numpy as np


from warpdem import SceneBuilder, Simulation  # noqa: E402
from warpdem.engine.device import describe_device  # noqa: E402
from warpdem.errors import SimulationError  # noqa: E402
from warpdem.io.files import write_atomic, write_csv  # noqa: E402
from warpdem.io.plots import pyplot, save_figure  # noqa: E402

INTEGRATORS = ("gear5", "verlet", "euler")
STEPS = (5, 7, 10, 14, 20, 28, 40, 57, 80, 113, 160, 200)
QUICK_STEPS = (7, 20, 57)
PHASES = (0.0, 0.25, 0.5, 0.75)
FLOOR = 1e-6
"""Errors below this are float32 round-off, not the scheme's truncation error."""
FIT_FLOOR = 10.0 * FLOOR
"""Orders are fitted only on errors above this (near the floor round-off bends the curves)."""


def sphere_mass(density: float, radius: float) -> float:
    return density * 4.0 / 3.0 * math.pi * radius**3


def contact_time(k: float, m_eff: float, e: float) -> tuple[float, float]:
    """(gamma_n in 1/s, T_c in s) of a linear spring-dashpot with restitution e."""
    zeta = -math.log(e) / math.sqrt(math.pi**2 + math.log(e) ** 2) if e < 1.0 else 0.0
    omega0 = math.sqrt(k / m_eff)
    gamma = 2.0 * zeta * omega0
    return gamma, math.pi / math.sqrt(omega0**2 - 0.25 * gamma**2)


def _simulation(builder, device, integrator, dt) -> Simulation:
    return Simulation(builder.finalize(device, check_overlaps=False), integrator=integrator, dt=dt, check_time_step=False)


# --- (a) undamped oscillation in permanent contact --------------------------------------------
def oscillation_error(integrator: str, steps_per_contact: float, device: str) -> float:
    g, radius, density, k = 9.81, 0.01, 2500.0, 100.0
    m = sphere_mass(density, radius)
    omega = math.sqrt(k / m)
    h0 = m * g / k
    amplitude = 0.5 * h0
    b = SceneBuilder(gravity=(0.0, 0.0, -g))
    b.add_material("m", density=density, normal_stiffness=k, restitution=1.0, friction=0.0)
    b.add_particle("m", radius, (0.0, 0.0, -h0 - amplitude))  # centre near z = 0 (float32 finest)
    b.add_plane((0.0, 0.0, -radius), (0.0, 0.0, 1.0), "m")
    sim = _simulation(b, device, integrator, (math.pi / omega) / steps_per_contact)
    worst, samples = 0.0, 64
    steps = max(1, round(4 * 2.0 * steps_per_contact / samples))
    for _ in range(samples):
        sim.step(steps)
        z = float(sim.state.position.numpy()[0, 2])
        worst = max(worst, abs(z - (-h0 - amplitude * math.cos(omega * sim.time))) / amplitude)
    return worst


# --- (b) damped normal impact ------------------------------------------------------------------
def impact_errors(integrator: str, steps_per_contact: float, device: str, e: float = 0.5) -> tuple[float, float]:
    k, radius, density, speed, gap = 1e5, 0.005, 2500.0, 0.5, 0.001
    m = sphere_mass(density, radius)
    _, t_c = contact_time(k, m, e)
    worst_e = worst_t = 0.0
    for phase in PHASES:
        b = SceneBuilder(gravity=(0.0, 0.0, 0.0))
        b.add_material("m", density=density, normal_stiffness=k, restitution=e, friction=0.0)
        b.add_particle("m", radius, (0.0, 0.0, radius + gap), velocity=(0.0, 0.0, -speed))
        b.add_plane((0.0, 0.0, 0.0), (0.0, 0.0, 1.0), "m")
        sim = _simulation(b, device, integrator, t_c / (steps_per_contact + phase))
        touch = gap / speed
        sim.step(int((touch + 1.6 * t_c) / sim.dt))
        z, v = float(sim.state.position.numpy()[0, 2]), float(sim.state.velocity.numpy()[0, 2])
        leave = sim.time - (z - radius) / v  # the free flight after the contact, extrapolated back
        worst_e = max(worst_e, abs(v / speed - e) / e)
        worst_t = max(worst_t, abs((leave - touch) - t_c) / t_c)
    return worst_e, worst_t


# --- (c) oblique impact with friction -------------------------------------------------------------
OBLIQUE = dict(radius=0.01, density=1200.0, k=5e4, e=0.7, mu=0.2, vn=0.5, vt=2.0, gap=0.0005)


def oblique_reference_spin() -> float:
    """Rebound spin (rad/s) from the exact normal history, in float64 quadrature."""
    p = OBLIQUE
    m = sphere_mass(p["density"], p["radius"])
    gamma, t_c = contact_time(p["k"], m, p["e"])
    omega_d = math.pi / t_c
    t = np.linspace(0.0, t_c, 2_000_001)
    decay = np.exp(-0.5 * gamma * t)
    h = p["vn"] / omega_d * decay * np.sin(omega_d * t)
    h_dot = p["vn"] * decay * (np.cos(omega_d * t) - 0.5 * gamma / omega_d * np.sin(omega_d * t))
    force = p["k"] * h + gamma * m * h_dot  # k_n h - gamma_n m (v . n), with v . n = -h'
    torque = p["mu"] * np.abs(force) * (p["radius"] - 0.5 * h)
    inertia = 0.4 * m * p["radius"] ** 2
    return float(np.trapezoid(torque, t) / inertia) if hasattr(np, "trapezoid") else float(np.trapz(torque, t) / inertia)


def oblique_error(integrator: str, steps_per_contact: float, device: str, reference: float) -> float:
    p = OBLIQUE
    m = sphere_mass(p["density"], p["radius"])
    _, t_c = contact_time(p["k"], m, p["e"])
    worst = 0.0
    for phase in PHASES:
        b = SceneBuilder(gravity=(0.0, 0.0, 0.0))
        b.add_material("m", density=p["density"], normal_stiffness=p["k"], tangential_stiffness=4e4,
                       restitution=p["e"], friction=p["mu"])
        b.add_particle("m", p["radius"], (0.0, 0.0, p["radius"] + p["gap"]), velocity=(p["vt"], 0.0, -p["vn"]))
        b.add_plane((0.0, 0.0, 0.0), (0.0, 0.0, 1.0), "m")
        sim = _simulation(b, device, integrator, t_c / (steps_per_contact + phase))
        sim.step(int((p["gap"] / p["vn"] + 1.6 * t_c) / sim.dt))
        spin = float(sim.state.angular_velocity.numpy()[0, 1])
        worst = max(worst, abs(spin - reference) / reference)
    return worst


# --- (d) long-run energy drift ---------------------------------------------------------------------
def energy_drift(integrator: str, steps_per_contact: float, device: str, impacts: int = 50) -> float:
    """|E_end - E_0| / E_0 of an undamped, frictionless sphere bouncing between two planes 1 mm
    further apart than its diameter, for ``impacts`` impacts (a deterministic long run: no chaos
    of a many-body collision sequence to blur the scheme's own drift)."""
    radius, density, k, speed, gap = 0.005, 2500.0, 1e5, 0.5, 0.001
    b = SceneBuilder(gravity=(0.0, 0.0, 0.0))
    b.add_material("m", density=density, normal_stiffness=k, restitution=1.0, friction=0.0)
    b.add_particle("m", radius, (0.0, 0.0, radius + 0.5 * gap), velocity=(0.0, 0.0, -speed))
    b.add_plane((0.0, 0.0, 0.0), (0.0, 0.0, 1.0), "m")
    b.add_plane((0.0, 0.0, 2.0 * radius + gap), (0.0, 0.0, -1.0), "m")
    _, t_c = contact_time(k, sphere_mass(density, radius), 1.0)
    sim = _simulation(b, device, integrator, t_c / steps_per_contact)
    start = sim.measure().kinetic_total
    sim.step(int(impacts * (gap / speed + t_c) / sim.dt))
    # Sampled between impacts (kinetic energy only): step on to the next free flight.
    while sim.measure().contacts:
        sim.step(1)
    return abs(sim.measure().kinetic_total - start) / start


# --- the study ---------------------------------------------------------------------------------------
CASES = ("oscillation", "impact restitution", "impact duration", "oblique spin", "energy drift")


def run_study(steps=STEPS, device="cpu", log=lambda text: None) -> list[dict]:
    reference = oblique_reference_spin()
    rows = []

    def add(case, integrator, n, error):
        rows.append(dict(case=case, integrator=integrator, steps_per_contact=n, error=error))

    for integrator in INTEGRATORS:
        for n in steps:
            log(f"{integrator} at {n} steps per contact ...")
            for case, measure in (("oscillation", lambda: oscillation_error(integrator, n, device)),
                                  ("impact", lambda: impact_errors(integrator, n, device)),
                                  ("oblique spin", lambda: oblique_error(integrator, n, device, reference)),
                                  ("energy drift", lambda: energy_drift(integrator, n, device))):
                try:
                    result = measure()
                except SimulationError:
                    result = (math.inf, math.inf) if case == "impact" else math.inf  # the scheme blew up
                if case == "impact":
                    add("impact restitution", integrator, n, result[0])
                    add("impact duration", integrator, n, result[1])
                else:
                    add(case, integrator, n, result)
    return rows


def fitted_order(rows, case, integrator) -> float:
    points = [(r["steps_per_contact"], r["error"]) for r in rows if r["case"] == case and r["integrator"] == integrator
              and math.isfinite(r["error"]) and r["error"] > FIT_FLOOR and r["steps_per_contact"] >= 10]
    if len(points) < 2:
        return float("nan")
    n, err = np.array(points, dtype=float).T
    return float(-np.polyfit(np.log(n), np.log(err), 1)[0])


def error_at(rows, case, integrator, n) -> float:
    for r in rows:
        if r["case"] == case and r["integrator"] == integrator and r["steps_per_contact"] == n:
            return r["error"]
    return float("nan")


def plot(path, rows, device_label) -> None:
    plt = pyplot()
    figure, axes = plt.subplots(1, len(CASES), figsize=(4.2 * len(CASES), 4.0))
    for axis, case in zip(axes, CASES):
        for integrator, marker in zip(INTEGRATORS, "os^"):
            pts = [(r["steps_per_contact"], r["error"]) for r in rows if r["case"] == case
                   and r["integrator"] == integrator and math.isfinite(r["error"]) and r["error"] > 0]
            if pts:
                n, err = np.array(pts).T
                order = fitted_order(rows, case, integrator)
                axis.loglog(n, err, marker + "-", label=f"{integrator} (order {order:.2f})")
        axis.axhline(FLOOR, color="0.6", lw=0.8, ls=":")
        axis.set_title(case)
        axis.set_xlabel("steps per contact time")
        axis.grid(True, which="both", alpha=0.3)
        axis.legend(fontsize=8)
    axes[0].set_ylabel("relative error")
    figure.suptitle(f"Integrator study ({device_label}; dotted: float32 floor)")
    figure.tight_layout()
    save_figure(figure, path, dpi=100)


def conclusion(rows, steps) -> list[str]:
    """Sentences the numbers support: who is more accurate where, and where each goes unstable."""
    lines = []
    for case in CASES:
        better = []
        for n in steps:
            errors = {i: error_at(rows, case, i, n) for i in INTEGRATORS}
            finite = {i: e for i, e in errors.items() if math.isfinite(e)}
            if finite:
                better.append((n, min(finite, key=finite.get), errors))
        winners = ", ".join(f"{n}: {w}" for n, w, _ in better)
        unstable = {i: [n for n in steps if not math.isfinite(error_at(rows, case, i, n))] for i in INTEGRATORS}
        blown = "; ".join(f"{i} diverged at {', '.join(map(str, ns))}" for i, ns in unstable.items() if ns)
        lines.append(f"- **{case}**: most accurate at each step count ({winners})" + (f"; {blown}." if blown else "."))
    gear_wins = sum(1 for case in CASES for n in steps if n >= 20 and min(
        INTEGRATORS, key=lambda i: error_at(rows, case, i, n) if math.isfinite(error_at(rows, case, i, n)) else math.inf)
        == "gear5")
    total = sum(1 for case in CASES for n in steps if n >= 20)
    lines.append(f"- At 20 or more steps per contact gear5 is the most accurate in {gear_wins} of {total} "
                 "(case, step count) points.")
    return lines


def report(path, rows, steps, device_label) -> None:
    out = io.StringIO()
    out.write(f"# Integrator study\n\nDevice: {device_label}. Command: `python tools/integrator_study.py`.\n"
              "Errors are relative (see the tool's docstring for each case's reference); `inf`: the run diverged.\n\n")
    out.write("## Fitted orders (error ~ (steps per contact)^-order, errors above 1e-5, n >= 10)\n\n")
    out.write("| case | " + " | ".join(INTEGRATORS) + " |\n| --- |" + " ---: |" * len(INTEGRATORS) + "\n")
    for case in CASES:
        out.write(f"| {case} | " + " | ".join(f"{fitted_order(rows, case, i):.2f}" for i in INTEGRATORS) + " |\n")
    out.write("\n## Errors\n\n")
    for case in CASES:
        out.write(f"### {case}\n\n| steps per contact | " + " | ".join(INTEGRATORS) + " |\n| ---: |"
                  + " ---: |" * len(INTEGRATORS) + "\n")
        for n in steps:
            out.write(f"| {n} | " + " | ".join(f"{error_at(rows, case, i, n):.3g}" for i in INTEGRATORS) + " |\n")
        out.write("\n")
    out.write("## What the data say\n\n" + "\n".join(conclusion(rows, steps)) + "\n")
    write_atomic(path, out.getvalue().encode())


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="runs/integrator_study")
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--quick", action="store_true", help="three step counts (CI)")
    args = parser.parse_args(argv)
    import warp as wp

    wp.init()
    steps = QUICK_STEPS if args.quick else STEPS
    rows = run_study(steps, args.device, log=lambda text: print(text, file=sys.stderr, flush=True))
    out = Path(args.out)
    write_csv(out / "integrator_study.csv", ("case", "integrator", "steps_per_contact", "error"), rows)
    label = describe_device(wp.get_device(args.device))
    plot(out / "integrator_study.png", rows, label)
    report(out / "integrator_study.md", rows, steps, label)
    print(f"outputs in {out}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
