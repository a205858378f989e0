"""Whether two versions of the kernels compile to the same CUDA code: PTX, kernel by kernel, no GPU needed.

    python tools/ptx_diff.py OLD [NEW] [--arch 90] [--out DIR]

OLD and NEW are git revisions of this repository or folders holding a ``kernels/`` tree (NEW:
this checkout). Each version's every kernel module is compiled ahead of time to PTX for
``sm_<arch>`` through Warp's NVRTC (present in the CPU wheels too), in a kernel cache of its own
and a process of its own; then each kernel's instructions, and each file's part before its first
kernel (global constants, device functions not inlined), are compared after removing what does
not change the code: comments, debug locations, the module's hash and file name in symbol names, the numbering
of labels (renumbered in order of appearance) and of local depots (the kernels' order in the
file). A CPU-side change that leaves every kernel identical cannot change CUDA speed or results,
which makes this the check for CPU work done without a GPU at hand. Prints the kernels that
differ with their opcode-count changes; writes ``ptx_diff.json`` under ``--out``. Exit status 0 when every kernel is identical, 1 when any
differs or is only in one version, 2 on bad input.
"""

from __future__ import annotations

import argparse
import collections
import importlib
import importlib.util
import re
import subprocess
import sys
import tarfile
import tempfile
from pathlib import Path

REPOSITORY = Path(__file__).resolve().parents[1]


def emit(kernels_dir: Path, out: Path, arch: int) -> None:
    """(In a child process.) Compile every module of ``kernels_dir`` to PTX under ``out``/<module>/."""
    import warp as wp

    wp.config.quiet = True
    wp.config.kernel_cache_dir = str(out / "cache")
    wp.init()
    # The kernels import only Warp and each other, so their folder loads as ``warpdem.kernels``
    # without the host package (whose import would find the installed kernels instead).
    spec = importlib.util.spec_from_file_location("warpdem.kernels", kernels_dir / "__init__.py",
                                                  submodule_search_locations=[str(kernels_dir)])
    package = importlib.util.module_from_spec(spec)
    sys.modules["warpdem.kernels"] = package
    spec.loader.exec_module(package)
    for path in sorted(kernels_dir.glob("*.py")):
        if path.stem == "__init__":
            continue
        module = importlib.import_module(f"warpdem.kernels.{path.stem}")
        try:
            wp.compile_aot_module(module, arch=arch, module_dir=str(out / path.stem), use_ptx=True)
        except RuntimeError as error:
            if "No compilable kernels" not in str(error):
                raise  # (modules of wp.func only compile into the modules that call them)


PREAMBLE = "(before the kernels)"
"""The name of a module's part before its first kernel (global constants, functions not inlined)."""
_SYMBOL_HASH = re.compile(r"_[0-9a-f]{7,}_cuda")
_INTERNAL = re.compile(r"_INTERNAL_\w*?_[0-9a-f]{7,}_cu_[0-9a-f]+")  # file-local symbols name the module's file
_LABEL = re.compile(r"\$L__\w+")
_DEPOT = re.compile(r"__local_depot\d+")
_ENTRY = re.compile(r"\.entry\s+([^\s(]+)\s*\(")


def kernel_instructions(ptx_root: Path) -> dict[str, list[str]]:
    """{module/kernel: normalised lines} of every ``.entry`` under ``ptx_root``, and of each file's part before them."""
    kernels = {}
    for path in sorted(ptx_root.glob("*/*.ptx")):
        text = path.read_text().replace("\x00", "")
        starts = [m.start() for m in re.finditer(r"^(?:\.visible\s+)?\.entry\s", text, re.M)] + [len(text)]
        # what precedes the first kernel (global constants, device functions not inlined) as a part of its own
        for part, (begin, end) in enumerate(zip([0] + starts[:-1], starts)):
            chunk = text[begin:end]
            entry = _ENTRY.search(chunk) if part else None
            name = _SYMBOL_HASH.sub("_cuda", entry.group(1)) if entry else PREAMBLE
            lines, labels = [], {}
            renumber = lambda match: labels.setdefault(match.group(0), f"$L{len(labels)}")  # noqa: E731
            for line in chunk.splitlines():
                line = line.split("//")[0].strip()
                if not line or line.startswith((".loc", ".file", ".section", "{", "}")):
                    continue
                # labels renumbered in order of appearance, so a branch to another place still differs
                line = _INTERNAL.sub("_INTERNAL_", _SYMBOL_HASH.sub("_cuda", line))
                lines.append(_DEPOT.sub("__local_depot", _LABEL.sub(renumber, line)))
            kernels[f"{path.parent.name}/{name}"] = lines
    return kernels


def _opcodes(lines: list[str]) -> collections.Counter:
    """How often each instruction occurs (predicate guards skipped; labels and directives not counted)."""
    counts = collections.Counter()
    for line in lines:
        tokens = line.split()
        if tokens[0].startswith("@") and len(tokens) > 1:
            tokens = tokens[1:]
        if not tokens[0].endswith(":") and not tokens[0].startswith("."):
            counts[tokens[0]] += 1
    return counts


def compare(old: dict[str, list[str]], new: dict[str, list[str]]) -> dict:
    identical, differ, only_old, only_new = [], {}, sorted(set(old) - set(new)), sorted(set(new) - set(old))
    for name in sorted(set(old) & set(new)):
        if old[name] == new[name]:
            identical.append(name)
            continue
        count_old, count_new = _opcodes(old[name]), _opcodes(new[name])
        differ[name] = dict(lines_old=len(old[name]), lines_new=len(new[name]),
                            opcode_changes={op: count_new[op] - count_old[op]
                                            for op in sorted(set(count_old) | set(count_new))
                                            if count_new[op] != count_old[op]})
    return dict(identical=identical, differ=differ, only_old=only_old, only_new=only_new)


def bad_input(message: str) -> None:
    print(message, file=sys.stderr)
    raise SystemExit(2)


def kernels_of(version: str, scratch: Path) -> Path:
    """The ``kernels/`` folder of ``version``: a folder holding one, or a git revision (archived into ``scratch``)."""
    folder = Path(version)
    if folder.is_dir():
        if not (folder / "kernels" / "__init__.py").is_file():
            bad_input(f"ptx_diff: {folder} holds no kernels/__init__.py (give a folder with the repository's "
                      f"kernels/ tree, or a git revision)")
        return folder.resolve() / "kernels"
    archive = scratch / "tree.tar"
    result = subprocess.run(["git", "-C", str(REPOSITORY), "archive", "--format=tar", "-o", str(archive), version,
                             "kernels"], capture_output=True, text=True)
    if result.returncode != 0:
        bad_input(f"ptx_diff: {version!r} is neither a folder nor a git revision of {REPOSITORY} "
                  f"with a kernels/ tree ({result.stderr.strip()})")
    with tarfile.open(archive) as tar:
        tar.extractall(scratch / "tree", filter="data")
    return scratch / "tree" / "kernels"


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("old", nargs="?", help="git revision or folder of the version to compare against")
    parser.add_argument("new", nargs="?", default=str(REPOSITORY), help="git revision or folder (default: this checkout)")
    parser.add_argument("--arch", type=int, default=90, help="CUDA compute capability x 10 (default 90: H100/H200)")
    parser.add_argument("--out", type=Path, default=None, help="folder for ptx_diff.json")
    parser.add_argument("--emit", nargs=2, metavar=("KERNELS_DIR", "OUT"), help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.emit:
        emit(Path(args.emit[0]), Path(args.emit[1]), args.arch)
        return 0
    if args.old is None:
        parser.error("the following arguments are required: old")
    with tempfile.TemporaryDirectory(prefix="ptx_diff_") as scratch:
        scratch = Path(scratch)
        found = {}
        for label, version in (("old", args.old), ("new", args.new)):
            print(f"ptx_diff: compiling {label} ({version}) for sm_{args.arch} ...", flush=True)
            (scratch / label).mkdir()
            kernels_dir = kernels_of(version, scratch / label)
            child = subprocess.run([sys.executable, __file__, "--arch", str(args.arch), "--emit", str(kernels_dir),
                                    str(scratch / label / "ptx")], capture_output=True, text=True)
            if child.returncode != 0:
                print(child.stdout + child.stderr, file=sys.stderr)
                bad_input(f"ptx_diff: compiling {version} failed (above)")
            found[label] = kernel_instructions(scratch / label / "ptx")
    report = dict(old=args.old, new=args.new, arch=args.arch, **compare(found["old"], found["new"]))
    for name, change in report["differ"].items():
        largest = sorted(change["opcode_changes"].items(), key=lambda item: -abs(item[1]))[:8]
        print(f"  differs: {name}: {change['lines_old']} -> {change['lines_new']} lines; largest count changes "
              + (", ".join(f"{op} {count:+d}" for op, count in largest) or "none (same instructions, other order)"))
    for label in ("only_old", "only_new"):
        for name in report[label]:
            print(f"  only in {label[5:]}: {name}")
    preambles = sum(name.endswith("/" + PREAMBLE) for name in report["identical"])
    print(f"ptx_diff: {len(report['identical']) - preambles} kernels identical (and {preambles} modules' parts before "
          f"their kernels), {len(report['differ'])} differ, {len(report['only_old'])} only in old, "
          f"{len(report['only_new'])} only in new")
    if args.out is not None:
        # (imported here, not at the top: the --emit child must not import the host package,
        # whose import loads the installed warpdem.kernels before emit() puts the tree's in place)
        sys.path.insert(0, str(REPOSITORY))
        from warpdem.io.files import write_json

        write_json(args.out / "ptx_diff.json", report)
    return 0 if not (report["differ"] or report["only_old"] or report["only_new"]) else 1


if __name__ == "__main__":
    sys.exit(main())
