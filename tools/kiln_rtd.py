"""Little's law from a finished kiln run's files: the mean residence time of the grains fed over a
span, those still inside at the end counted, against the mean hold-up / feed rate of the span.

    python tools/kiln_rtd.py RUN_DIR [--from T] [--to T] [--json OUT.json]

Reads RUN_DIR/exits.csv (entry and exit time of each grain discharged), RUN_DIR/mass.csv (the
hold-up and the grains fed, row by row) and the fed grains still inside at the end: inside.csv
(id, entry time), or, for a run written before inside.csv existed, state.npz's ids, whose entry
times are interpolated from the exited grains' (fed grains take ids in the order they enter,
and a pass's grains share its time: exact within one pass). The span is [--from, --to) of entry
times (default: from the first row of the last stage of mass.csv to the end); the mean follows
``warpdem.analysis.kiln.cohort_residence`` (Kaplan-Meier for the grains still inside, the last
exits' tail exponential).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import numpy as np

from warpdem.analysis.kiln import cohort_residence
from warpdem.errors import SceneError
from warpdem.io.inputs import read_csv_rows, read_npz, read_text


def read_csv(path: Path) -> dict:
    """The columns of one of a run's CSV files by header name (strings; a clear error where the file
    is missing, unreadable or ragged)."""
    rows = read_csv_rows(path, what="kiln run file", key=path.name)
    if not rows:
        raise SceneError("is empty: not a file of a kiln run", key=path.name, file=str(path))
    (_, header), body = rows[0], rows[1:]
    ragged = next((number for number, cells in body if len(cells) != len(header)), None)
    if ragged is not None:
        raise SceneError(f"line {ragged} has not the {len(header)} columns of its header", key=path.name,
                         file=str(path))
    cells = np.array([cells for _, cells in body], dtype=str).reshape(-1, len(header))
    return {name: cells[:, k] for k, name in enumerate(header)}


def inside_entries(run: Path, exits: dict) -> tuple[np.ndarray, str]:
    """Entry times of the fed grains inside at the end, and how they were found."""
    if (run / "inside.csv").is_file():
        inside = read_csv(run / "inside.csv")
        return inside["entry_time"].astype(float), "inside.csv"
    state = read_npz(run / "state.npz", what="kiln run's state", key="state.npz")
    summary = json.loads(read_text(run / "summary.json", what="kiln run's summary", key="summary.json"))
    initial = int(summary["particles_at_start"])
    ids = exits["id"].astype(np.int64)
    entry = exits["entry_time"].astype(float)
    fed = np.isfinite(entry)
    if not fed.any():
        raise SystemExit(f"{run}: no inside.csv and no fed grain has left yet: the entry times of the grains inside "
                         "cannot be found (a run of this version writes inside.csv)")
    inside_ids = state["id"].astype(np.int64)
    return entry_times_by_id(inside_ids[inside_ids >= initial], ids[fed], entry[fed]), \
        "state.npz ids, entry times interpolated by id"


def entry_times_by_id(ids, known_ids, known_entry) -> np.ndarray:
    """Entry times of fed grains from those of others: fed grains take ids in the order they
    enter, so a grain's entry time lies between those of the known grains of the ids beside its
    own (interpolated: exact where both are of the same pass, within one pass otherwise)."""
    order = np.argsort(known_ids)
    return np.interp(np.asarray(ids, dtype=np.float64), np.asarray(known_ids, dtype=np.float64)[order],
                     np.asarray(known_entry, dtype=np.float64)[order])


def main(argv=None) -> int:
    try:
        return little(argv)
    except SceneError as error:  # (a missing or damaged file of the run: one line)
        print(f"kiln_rtd: {error}", file=sys.stderr)
        return 2


def little(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("run")
    parser.add_argument("--from", dest="start", type=float)
    parser.add_argument("--to", dest="stop", type=float)
    parser.add_argument("--json")
    args = parser.parse_args(argv)
    run = Path(args.run)
    mass = read_csv(run / "mass.csv")
    time = mass["time"].astype(float)
    stages = mass["stage"]
    start = args.start if args.start is not None else float(time[np.flatnonzero(stages == stages[-1])[0]])
    end = float(time[-1])
    stop = args.stop if args.stop is not None else end
    exits = read_csv(run / "exits.csv")
    entry = exits["entry_time"].astype(float)
    exit_time = exits["exit_time"].astype(float)
    inside, source = inside_entries(run, exits)
    in_span = (entry >= start) & (entry < stop)
    inside = inside[(inside >= start) & (inside < stop)]
    result = cohort_residence(np.concatenate([entry[in_span], inside]),
                              np.concatenate([exit_time[in_span], np.full(inside.size, np.nan)]), end)
    rows = (time >= start) & (time <= end)
    inserted_kg = mass["inserted_kg"].astype(float)
    first, last = np.flatnonzero(rows)[[0, -1]]
    feed = (inserted_kg[last] - inserted_kg[first]) / (time[last] - time[first])
    holdup = float(np.mean(mass["inside_kg"].astype(float)[rows]))
    little = holdup / feed
    report = dict(run=str(run), span=[start, stop], end=end, inside_from=source, feed_kg_s=feed, holdup_kg=holdup,
                  tau_little=little, tau_rtd=result["mean"], ratio=result["mean"] / little,
                  ratio_exits_only=result["mean_of_exits"] / little, cohort=result)
    print(f"{run}: grains fed in [{start:.4g}, {stop:.4g}) s: {result['grains']} ({result['censored']} still inside at "
          f"{end:.4g} s; {source}); tau RTD {result['mean']:.4g} s (exits only {result['mean_of_exits']:.4g}, tail "
          f"{100 * result.get('tail_share', math.nan):.2g} %), hold-up / feed {holdup:.4g} kg / {feed:.4g} kg/s = "
          f"{little:.4g} s: ratio {report['ratio']:.4f}")
    if args.json:
        Path(args.json).write_text(json.dumps(report, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
