"""Seeded hostile inputs for the command line: mutations of the shipped scenes (their values, keys
and bytes) and of the arguments, each with the outcome it must have.

    cases = make_cases(seed=20, count=300)        # [Case, ...]
    outcome = run_case(case, tmp_path)            # in-process main(), a time limit per case

Expectations: ``"bad"`` must exit 2 with one line naming the problem; ``"either"`` (a mutation that
may or may not stay valid, e.g. a value set to 0) must exit 0 (its outputs written), 2 (refused)
or 1 (a run that stopped, one line); no case may raise (a traceback), hang past its time limit,
or print more than the one line of a refusal. ``python tests/fuzz_inputs.py`` runs them all and
prints the tally (the closing note of the hardening issue quotes it).
"""

from __future__ import annotations

import contextlib
import io
import random
import shutil
import signal
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

ROOT = Path(__file__).resolve().parents[1]
SCENES = ROOT / "scenes"
CASE_SECONDS = 90.0
"""Time limit of one case (a valid shortened scene runs in a few seconds on one CPU core)."""

# Each shipped scene shortened to a run of a few seconds (the mutations are applied on top).
QUICK_DRUM = ["stages.0.relative_kinetic_energy_below=0.9", "stages.0.min_duration=0.002",
              "stages.0.max_duration=0.2", "stages.1.revolutions=0.001"]
BASES = {
    "pair_impact": ["simulation.duration=0.002"],
    "wall_impact": ["simulation.duration=0.002"],
    "oblique_impact": ["simulation.duration=0.002"],
    "incline": ["simulation.duration=0.01"],
    "box_fill": ["lattices.0.counts=[3,3,3]", "simulation.duration=0.005"],
    "sphere_bed": ["simulation.duration=0.005"],
    "rotating_drum": ["drum.fill_fraction=0.1", *QUICK_DRUM],
    "bidisperse_drum": ["drum.fill_fraction=0.1", *QUICK_DRUM],
}
HOSTILE = {
    # (TOML text, expectation for a scalar number, for a component of a list of numbers)
    "string": ('"zzz"', "bad", "bad"),
    "bool": ("true", "bad", "bad"),
    "nested": ("[[[[[1.0]]]]]", "bad", "bad"),
    "deep": ("[" * 40 + "1.0" + "]" * 40, "bad", "bad"),
    "table": ("{ a = 1 }", "bad", "bad"),
    "nan": ("nan", "bad", "bad"),
    "inf": ("-inf", "bad", "bad"),
    "huge": ("1e300", "bad", "bad"),
    "big_int": ("1" + "0" * 40, "bad", "bad"),
    "tiny": ("1e-300", "bad", "either"),
    "zero": ("0", "either", "either"),
    "negative": ("-1.0", "either", "either"),
    "empty_list": ("[]", "bad", "bad"),
}
BINARY = {
    "png": b"\x89PNG\r\n\x1a\n\x00\x00\x00\rIHDR",
    "utf16": None,  # the scene re-encoded
    "nul": b"\x00\x01\x02garbage\x00",
}


@dataclass
class Case:
    name: str
    args: list
    expect: str
    """"bad" (exit 2), "good" (exit 0) or "either"."""
    files: dict = field(default_factory=dict)
    """Files to write first: name -> bytes (``{tmp}`` in args is the case's folder)."""
    copy_data: bool = False


def _leaves(table, path=()):
    """(path, value) of every number in a scene table (lists of numbers: each component)."""
    if isinstance(table, dict):
        for key, value in table.items():
            yield from _leaves(value, path + (key,))
    elif isinstance(table, list):
        if table and all(isinstance(v, dict) for v in table):
            for k, value in enumerate(table):
                yield from _leaves(value, path + (k,))
        elif table and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in table):
            for k in range(len(table)):
                yield path, table, k
    elif isinstance(table, (int, float)) and not isinstance(table, bool):
        yield path, None, None


def _toml(value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return repr(value)
    if isinstance(value, list):
        return "[" + ", ".join(_toml(v) for v in value) + "]"
    if isinstance(value, str):
        return '"' + value + '"'
    return str(value)


def _scene_args(scene: str, extra: list) -> list:
    args = ["run", str(SCENES / f"{scene}.toml"), "--out", "{tmp}/out", "--device", "cpu", "--quiet"]
    for item in BASES[scene] + extra:
        args += ["--set", item]
    return args


def make_cases(seed: int = 20, count: int = 300) -> list[Case]:
    """``count`` seeded cases (plus the fixed ones: every base scene valid, the binary files,
    the bad arguments)."""
    rng = random.Random(seed)
    cases = [Case(f"valid {scene}", _scene_args(scene, []), "good") for scene in BASES]
    tables = {scene: tomllib.loads((SCENES / f"{scene}.toml").read_text()) for scene in BASES}
    texts = {scene: (SCENES / f"{scene}.toml").read_bytes() for scene in BASES}
    # files that are not UTF-8 TOML text
    for scene in ("pair_impact", "rotating_drum"):
        for kind, data in BINARY.items():
            data = texts[scene].decode().encode("utf-16") if data is None else data
            cases.append(Case(f"{kind} file ({scene})", ["run", "{tmp}/scene.toml", "--out", "{tmp}/out", "--quiet"],
                              "bad", files={"scene.toml": data}))
        stray = texts[scene].replace(b"\n", b"\n# caf\xe9\n", 1)
        cases.append(Case(f"stray byte ({scene})", ["run", "{tmp}/scene.toml", "--out", "{tmp}/out", "--quiet"],
                          "bad", files={"scene.toml": stray}))
    cases.append(Case("binary wall-sphere CSV", _scene_args("sphere_bed", []), "bad",
                      files={"data/sphere_bed.csv": b"\x89PNG\r\n\x1a\n\x00"}, copy_data=True))
    cases[-1].args[1] = "{tmp}/scene.toml"
    cases[-1].files["scene.toml"] = texts["sphere_bed"]
    # arguments
    pair = SCENES / "pair_impact.toml"
    for name, args in {
        "no such scene": ["run", "{tmp}/missing.toml"],
        "scene is a folder": ["run", "{tmp}"],
        "--set without =": ["run", str(pair), "--set", "simulation.duration"],
        "--set of no key": ["run", str(pair), "--set", "=1"],
        "--set index past the end": ["run", str(pair), "--set", "particles.9.radius=0.1"],
        "--set into a value": ["run", str(pair), "--set", "simulation.duration.x=1"],
        "--set deep": ["run", str(pair), "--set", "simulation.duration=" + "[" * 200 + "]" * 200],
        "bad device": ["run", str(pair), "--device", "tpu"],
        "cuda absent or index too high": ["run", str(pair), "--device", "cuda:99"],
        "--out is a file": ["run", str(pair), "--out", str(pair)],
        "--out under a file": ["run", str(pair), "--out", str(pair / "x")],
        "--out under /dev/null": ["run", str(pair), "--out", "/dev/null/x"],
        "--out under /proc": ["run", str(pair), "--out", "/proc/warpdem-x"],
        "resume a scene file": ["resume", str(pair), "--out", "{tmp}/out"],
        "resume a missing file": ["resume", "{tmp}/missing.ckpt.npz"],
        "render a missing file": ["render", "{tmp}/missing.usdc", "--out", "{tmp}/frames"],
        "lattice of 1e15 grains": _scene_args("box_fill", ["lattices.0.counts=[100000,100000,100000]"]),
        "lattice of 3e8 grains": _scene_args("box_fill", ["lattices.0.counts=[1000,1000,300]"]),
        "drum of 10 m": _scene_args("rotating_drum", ["drum.radius=10.0", "drum.fill_fraction=0.35"]),
        "drum of 1000 m": _scene_args("rotating_drum", ["drum.length=1000.0", "drum.fill_fraction=0.35"]),
        "wall spheres of 1 um": _scene_args("rotating_drum", ["drum.wall_sphere_radius=1e-6"]),
        "neighbor_capacity 1e12": _scene_args("pair_impact", ["simulation.neighbor_capacity=1e12"]),
        "min_steps_per_contact 1e12": _scene_args("pair_impact", ["simulation.min_steps_per_contact=1e12"]),
        "stiffness 1e30": _scene_args("pair_impact", ["materials.glass.normal_stiffness=1e30"]),
        "gravity 1e38": _scene_args("pair_impact", ["simulation.gravity=[0,0,1e38]"]),
        "position 1e39": _scene_args("pair_impact", ["particles.0.position=[1e39,0,0]"]),
        "position 1e20": _scene_args("pair_impact", ["particles.0.position=[1e20,0,0]"]),
        "density 1e-300": _scene_args("pair_impact", ["materials.glass.density=1e-300"]),
        "density 1e-29": _scene_args("pair_impact", ["materials.glass.density=1e-29"]),
        "radius 1e-300": _scene_args("pair_impact", ["particles.0.radius=1e-300"]),
        "radius 1e-20": _scene_args("pair_impact", ["particles.0.radius=1e-20"]),
        "fps 1e9 for 1e4 s": _scene_args("pair_impact", ["simulation.fps=1e9", "simulation.duration=1e4"]),
        "output_interval 1e-9 for 10 s": _scene_args("pair_impact", ["simulation.output_interval=1e-9",
                                                                     "simulation.duration=10.0"]),
    }.items():
        args = args + ([] if "--out" in args or args[0] == "render" else ["--out", "{tmp}/out"])
        cases.append(Case(name, args + ([] if "--quiet" in args else ["--quiet"]), "bad"))
    scenes = list(BASES)
    while len(cases) < count:
        scene = rng.choice(scenes)
        table = tables[scene]
        kind = rng.random()
        if kind < 0.6:  # a hostile value in place of a number
            path, owner, index = rng.choice(list(_leaves(table)))
            name = rng.choice(list(HOSTILE))
            text, scalar, component = HOSTILE[name]
            key = ".".join(str(p) for p in path)
            if owner is None:
                value, expect = text, scalar
            else:
                items = [_toml(v) for v in owner]
                items[index] = text
                value, expect = "[" + ", ".join(items) + "]", component
            if key in {"fps", "simulation.fps"} and name == "zero":
                expect = "either"
            cases.append(Case(f"{scene}: {key}{'' if owner is None else f'[{index}]'} = {name}",
                              _scene_args(scene, [f"{key}={value}"]), expect))
        elif kind < 0.7:  # an unknown key in a table that exists
            tables_here = [p for p, _, _ in _leaves(table)]
            path = rng.choice(tables_here)[:-1] or ("simulation",)
            key = ".".join(str(p) for p in path) + ".zzz_unknown"
            cases.append(Case(f"{scene}: unknown key {key}", _scene_args(scene, [f"{key}=1.0"]), "bad"))
        elif kind < 0.85:  # a line of the file deleted
            lines = texts[scene].split(b"\n")
            candidates = [k for k, line in enumerate(lines) if b"=" in line and not line.lstrip().startswith(b"#")]
            k = rng.choice(candidates)
            edited = b"\n".join(lines[:k] + lines[k + 1:])
            cases.append(Case(f"{scene}: line {k + 1} deleted ({lines[k].split(b'=')[0].strip().decode()})",
                              _scene_args(scene, [])[:1] + ["{tmp}/scene.toml"] + _scene_args(scene, [])[2:],
                              "either", files={"scene.toml": edited}, copy_data=scene == "sphere_bed"))
        else:  # bytes flipped or the file cut short
            data = bytearray(texts[scene])
            if rng.random() < 0.5:
                for _ in range(rng.randint(1, 4)):
                    data[rng.randrange(len(data))] = rng.randrange(256)
                what = "bytes flipped"
            else:
                data = data[: rng.randrange(len(data))]
                what = "cut short"
            cases.append(Case(f"{scene}: {what} #{len(cases)}",
                              _scene_args(scene, [])[:1] + ["{tmp}/scene.toml"] + _scene_args(scene, [])[2:],
                              "either", files={"scene.toml": bytes(data)}, copy_data=scene == "sphere_bed"))
    return cases[:count]


class CaseTimeout(BaseException):
    """A case ran past its time limit (raised in the main thread by the timer)."""


@dataclass
class Outcome:
    code: int | None
    stderr: str
    seconds: float
    error: str = ""
    """An exception that escaped main() (a traceback on the command line), or a timeout."""

    def problems(self, expect: str) -> list[str]:
        found = []
        if self.error:
            found.append(self.error)
            return found
        lines = [line for line in self.stderr.splitlines() if line.strip()]
        if expect == "bad" and self.code != 2:
            found.append(f"exit {self.code}, expected 2 (refused)")
        if expect == "good" and self.code != 0:
            found.append(f"exit {self.code}, expected 0: {lines[-1] if lines else ''}")
        if self.code not in (0, 1, 2):
            found.append(f"exit {self.code}")
        if self.code == 2 and (len(lines) != 1 or not lines[0].startswith("warpdem: error: ")):
            found.append(f"a refusal of {len(lines)} lines: {lines[:3]}")
        if self.code == 1 and not lines[-1].startswith("warpdem: run stopped: "):
            found.append(f"a stop without its line: {lines[-3:]}")
        if "Traceback" in self.stderr:
            found.append("a traceback")
        return found


def run_case(case: Case, folder: Path, seconds: float = CASE_SECONDS) -> Outcome:
    """Run one case through ``warpdem.cli.main`` in this process, stderr captured, with a timer."""
    from warpdem.cli import main

    folder.mkdir(parents=True, exist_ok=True)
    if case.copy_data:
        shutil.copytree(SCENES / "data", folder / "data", dirs_exist_ok=True)
    for name, data in case.files.items():
        (folder / name).parent.mkdir(parents=True, exist_ok=True)
        (folder / name).write_bytes(data)
    args = [a.replace("{tmp}", str(folder)) for a in case.args]
    stderr = io.StringIO()

    def expire(signum, frame):
        raise CaseTimeout()

    previous = signal.signal(signal.SIGALRM, expire)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    start = time.perf_counter()
    try:
        with contextlib.redirect_stderr(stderr), contextlib.redirect_stdout(io.StringIO()):
            code = main(args)
        error = ""
    except CaseTimeout:
        code, error = None, f"no answer within {seconds:g} s (a hang)"
    except SystemExit as exit_:
        code, error = exit_.code, ""
    except BaseException as exception:  # noqa: BLE001 - what escapes main() is a traceback for the user
        code, error = None, f"{type(exception).__name__}: {exception}"
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, previous)
    return Outcome(code, stderr.getvalue(), time.perf_counter() - start, error)


if __name__ == "__main__":
    import argparse
    import tempfile

    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seed", type=int, default=20)
    parser.add_argument("--count", type=int, default=300)
    parser.add_argument("--show", action="store_true", help="print every case's outcome")
    options = parser.parse_args()
    tally: dict[tuple, int] = {}
    failures = []
    with tempfile.TemporaryDirectory() as scratch:
        for k, case in enumerate(make_cases(options.seed, options.count)):
            outcome = run_case(case, Path(scratch) / f"case{k}")
            problems = outcome.problems(case.expect)
            tally[(case.expect, outcome.code)] = tally.get((case.expect, outcome.code), 0) + 1
            if problems:
                failures.append((case, problems))
            if options.show or problems:
                last = outcome.stderr.strip().splitlines()[-1:] or [""]
                print(f"{k:4d} {outcome.seconds:6.2f}s exit {outcome.code} [{case.expect}] {case.name}: "
                      f"{'; '.join(problems) if problems else last[0][:160]}", flush=True)
    print("outcomes (expected, exit code): count")
    for (expect, code), number in sorted(tally.items(), key=str):
        print(f"  {expect:6s} exit {code}: {number}")
    print(f"{len(failures)} cases failed")
    sys.exit(1 if failures else 0)
