"""Kernel conventions (kernels/__init__.py), checked on the source: every module compiles without
adjoints, array types are written as subscripts, and an array a kernel or function writes (an
element assigned, an atomic, or handed to a function's ``_out`` parameter) is named ``*_out``,
while an array named ``*_out`` is written."""

import ast
from pathlib import Path

import pytest

KERNELS = Path(__file__).resolve().parents[1] / "kernels"
MODULES = sorted(p for p in KERNELS.glob("*.py") if p.name != "__init__.py")
ATOMICS = {"atomic_add", "atomic_sub", "atomic_min", "atomic_max", "atomic_cas", "atomic_exch", "atomic_and",
           "atomic_or", "atomic_xor"}


def decorated(node, names) -> bool:
    for decorator in node.decorator_list:
        target = decorator.func if isinstance(decorator, ast.Call) else decorator
        if isinstance(target, ast.Attribute) and target.attr in names:
            return True
    return False


def is_array(annotation) -> bool:
    text = ast.unparse(annotation) if annotation is not None else ""
    return text.startswith("wp.array") or text.startswith("wp.indexedarray")


def device_functions():
    """(module, function node) of every @wp.kernel and @wp.func, and a map name -> parameter names."""
    found, signatures = [], {}
    for path in MODULES:
        tree = ast.parse(path.read_text())
        for node in ast.walk(tree):
            if isinstance(node, ast.FunctionDef) and decorated(node, {"kernel", "func"}):
                found.append((path.name, node))
                signatures[node.name] = [a.arg for a in node.args.args]
    return found, signatures


FUNCTIONS, SIGNATURES = device_functions()


def written_arrays(node) -> set[str]:
    arrays = {a.arg for a in node.args.args if is_array(a.annotation)}
    written = set()
    for inner in ast.walk(node):
        if isinstance(inner, (ast.Assign, ast.AugAssign)):
            targets = inner.targets if isinstance(inner, ast.Assign) else [inner.target]
            for target in targets:
                for element in target.elts if isinstance(target, ast.Tuple) else [target]:
                    base = element
                    while isinstance(base, ast.Subscript):
                        base = base.value
                    if base is not element and isinstance(base, ast.Name):
                        written.add(base.id)
        if isinstance(inner, ast.Call):
            name = inner.func.attr if isinstance(inner.func, ast.Attribute) else getattr(inner.func, "id", "")
            if name in ATOMICS and inner.args and isinstance(inner.args[0], ast.Name):
                written.add(inner.args[0].id)
            for position, argument in enumerate(inner.args):
                parameters = SIGNATURES.get(name, [])
                if isinstance(argument, ast.Name) and position < len(parameters) and parameters[position].endswith("_out"):
                    written.add(argument.id)
    return written & arrays


def test_every_kernel_module_turns_adjoints_off():
    for path in MODULES:
        text = path.read_text()
        if "@wp.kernel" in text or "@wp.func" in text:
            assert 'wp.set_module_options({"enable_backward": False})' in text, path.name


def test_array_types_are_subscripts():
    for path in MODULES:
        assert "wp.array(dtype" not in path.read_text().replace(" ", ""), path.name


@pytest.mark.parametrize("module, function", FUNCTIONS, ids=[f"{m}:{f.name}" for m, f in FUNCTIONS])
def test_written_arrays_and_only_they_end_in_out(module, function):
    written = written_arrays(function)
    arrays = [a.arg for a in function.args.args if is_array(a.annotation)]
    for name in arrays:
        if name in written:
            assert name.endswith("_out"), f"{module}:{function.name} writes {name}: name it {name}_out"
        else:
            assert not name.endswith("_out"), f"{module}:{function.name} never writes {name}"
