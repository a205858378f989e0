"""Pictures of a run: the kinetic energy over time (the seed's Figure 4.4) and a transverse view of
the bed. Written off-screen (matplotlib's Agg backend) and atomically."""

from __future__ import annotations

import io

import numpy as np

from warpdem.io.files import write_atomic


def pyplot():
    """matplotlib.pyplot on the off-screen Agg backend."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def save_figure(figure, path, dpi: int = 120) -> None:
    """Write ``figure`` as a PNG atomically and close it."""
    buffer = io.BytesIO()
    figure.savefig(buffer, format="png", dpi=dpi)
    pyplot().close(figure)
    write_atomic(path, buffer.getvalue())


def energy_plot(path, rows: list[dict], title: str = "") -> None:
    """Total kinetic energy vs time on a log axis, one colour per stage, boundaries marked."""
    plt = pyplot()
    figure, axes = plt.subplots(figsize=(8, 4.5))
    time = np.array([r["time"] for r in rows])
    energy = np.array([r["kinetic_total"] for r in rows])
    stages = [r.get("stage", "") for r in rows]
    names = list(dict.fromkeys(stages))
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    positive = energy > 0
    for k, name in enumerate(names):
        mask = np.array([s == name for s in stages]) & positive
        if mask.any():
            axes.semilogy(time[mask], energy[mask], color=colors[k % len(colors)], label=name or "run")
    for k, name in enumerate(names[1:], start=1):
        start = time[stages.index(name)]
        axes.axvline(start, color="0.5", linestyle="--", linewidth=0.8)
        axes.annotate(name, (start, 1.0), xycoords=("data", "axes fraction"), xytext=(3, -12),
                      textcoords="offset points", color="0.3", fontsize=9)
    axes.set_xlabel("time (s)")
    axes.set_ylabel("total kinetic energy (J)")
    axes.set_title(title or "Total kinetic energy")
    axes.grid(True, which="both", alpha=0.3)
    axes.legend(loc="best")
    figure.tight_layout()
    save_figure(figure, path)


def bed_snapshot(path, positions, radii, species_index, colors, names, center, axis, up, drum_radius,
                 wall_spheres=None, wall_sphere_radius=0.0, title: str = "", mesh_triangles=()) -> None:
    """The bed seen along the drum axis: every grain a disc of its radius, coloured by species;
    wall spheres (one radius or one each: those within their radius of the drum's middle
    cross-section, the lining's ring and a sphere lifter's rows) and mesh walls (``mesh_triangles``:
    world corners (T, 3, 3) per mesh, projected down the axis: a lifter's profile) in grey."""
    from matplotlib.collections import EllipseCollection, PolyCollection
    from matplotlib.patches import Circle, Patch

    plt = pyplot()
    side = np.cross(up, axis)
    offset = np.asarray(positions, np.float64) - center
    x, y = offset @ side, offset @ up
    figure, axes = plt.subplots(figsize=(6, 6))
    axes.add_patch(Circle((0.0, 0.0), drum_radius, fill=False, color="0.3", linewidth=1.0))
    for corners in mesh_triangles:
        c = np.asarray(corners, np.float64) - center
        axes.add_collection(PolyCollection(np.stack([c @ side, c @ up], axis=-1), facecolors="0.7",
                                           edgecolors="0.7", linewidths=0.2))
    if wall_spheres is not None and len(wall_spheres):
        w = np.asarray(wall_spheres, np.float64) - center
        r_w = np.broadcast_to(np.asarray(wall_sphere_radius, np.float64), (len(w),))
        near = np.abs(w @ axis - np.median(w @ axis)) <= r_w  # one ring of the lining, a lifter's rows
        diameters = 2.0 * r_w[near]
        axes.add_collection(EllipseCollection(diameters, diameters, 0.0, units="xy", offsets=np.c_[w[near] @ side,
                                              w[near] @ up], offset_transform=axes.transData, facecolors="0.75",
                                              edgecolors="0.5", linewidths=0.3))
    wall_sphere_radius = float(np.max(wall_sphere_radius, initial=0.0))
    order = np.argsort(offset @ axis)  # far grains first, near ones on top
    diameters = 2.0 * np.asarray(radii)[order]
    face = np.asarray(colors)[np.asarray(species_index)[order]]
    axes.add_collection(EllipseCollection(diameters, diameters, 0.0, units="xy", offsets=np.c_[x[order], y[order]],
                                          offset_transform=axes.transData, facecolors=face, edgecolors="0.2",
                                          linewidths=0.2))
    limit = 1.08 * (drum_radius + 2.0 * wall_sphere_radius)
    axes.set_xlim(-limit, limit)
    axes.set_ylim(-limit, limit)
    axes.set_aspect("equal")
    axes.set_xlabel("across the axis (m)")
    axes.set_ylabel("up (m)")
    axes.set_title(title or "Bed, transverse view")
    axes.legend(handles=[Patch(color=c, label=n) for c, n in zip(colors, names)], loc="upper right", fontsize=8)
    figure.tight_layout()
    save_figure(figure, path)


def plot_mass(rows: list[dict], path) -> None:
    """A kiln's books over time: hold-up (kg) and the feed and discharge rates (kg/s)."""
    plt = pyplot()
    figure, (top, bottom) = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    time = np.array([r["time"] for r in rows])
    top.plot(time, [r["inside_kg"] for r in rows], color="k")
    top.set_ylabel("hold-up (kg)")
    bottom.plot(time, [r["feed_rate_kg_s"] for r in rows], label="feed")
    bottom.plot(time, [r["discharge_rate_kg_s"] for r in rows], label="discharge")
    bottom.set_ylabel("rate (kg/s)")
    bottom.set_xlabel("time (s)")
    for k in range(1, len(rows)):  # the stages' starts (a step in feed begins with one)
        if rows[k].get("stage") != rows[k - 1].get("stage"):
            for axes in (top, bottom):
                axes.axvline(rows[k - 1]["time"], color="gray", linestyle=":")
            top.annotate(str(rows[k].get("stage", "")), (rows[k - 1]["time"], top.get_ylim()[1]), fontsize=8,
                         va="top", ha="left", color="gray")
    bottom.legend()
    top.set_title("inside, fed and discharged (mass.csv)")
    figure.tight_layout()
    save_figure(figure, path)


def plot_rtd(rtd, path) -> None:
    """The residence time distribution E(t) of the grains that passed through, with its mean."""
    plt = pyplot()
    figure, axes = plt.subplots(figsize=(8, 4.5))
    rows = rtd.histogram()
    centers = [(r[0] + r[1]) / 2 for r in rows]
    axes.bar(centers, [r[3] for r in rows], width=[r[1] - r[0] for r in rows], color="tab:orange", alpha=0.8)
    summary = rtd.summary()
    axes.axvline(summary["mean"], color="k", linestyle="--",
                 label=f"mean {summary['mean']:.3g} s, sigma^2/tau^2 = {summary['dimensionless_variance']:.3g}")
    axes.set_xlabel("residence time (s)")
    axes.set_ylabel("E(t) (1/s)")
    axes.set_title(f"residence time distribution ({summary['count']} grains)")
    axes.legend()
    figure.tight_layout()
    save_figure(figure, path)
