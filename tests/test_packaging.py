"""warpdem.kernels is the repository's top-level kernels/ folder, in an editable install and in a
built wheel, and no top-level module "kernels" (an unrelated package) is ever imported."""

import json
import shutil
import subprocess
import sys
import zipfile
from importlib import metadata
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PROBE = ("import sys, warpdem, warpdem.kernels, warpdem.kernels.contact_forces, warpdem.engine.simulation; "
         "print(warpdem.kernels.__file__); print('kernels' in sys.modules)")


def is_editable() -> bool:
    # Any installed warpdem distribution (a build may leave warpdem.egg-info in the checkout).
    for dist in metadata.distributions(name="warpdem"):
        direct = dist.read_text("direct_url.json")
        if direct and json.loads(direct).get("dir_info", {}).get("editable"):
            return True
    return False


def test_no_top_level_kernels_module_in_this_process():
    import warpdem.kernels  # noqa: F401

    assert "kernels" not in sys.modules


def test_editable_install_maps_warpdem_kernels_to_the_kernels_folder():
    if not is_editable():
        pytest.skip("warpdem is not installed in editable mode here (the README installs it so)")
    out = subprocess.run([sys.executable, "-c", PROBE], capture_output=True, text=True, cwd="/", check=True)
    path, leaked = out.stdout.split()
    assert Path(path).resolve() == ROOT / "kernels" / "__init__.py"
    assert leaked == "False"


def test_built_wheel_installs_kernels_as_warpdem_kernels(tmp_path):
    # Built from a copy, so that no build/ or egg-info is left in the checkout.
    source, wheel_dir, target = tmp_path / "source", tmp_path / "wheel", tmp_path / "site"
    source.mkdir()
    for name in ("pyproject.toml", "README.md"):
        shutil.copy(ROOT / name, source / name)
    for name in ("warpdem", "kernels"):
        shutil.copytree(ROOT / name, source / name, ignore=shutil.ignore_patterns("__pycache__"))
    subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q", "-w",
                    str(wheel_dir), str(source)], check=True, capture_output=True)
    (wheel,) = wheel_dir.glob("warpdem-*.whl")
    names = zipfile.ZipFile(wheel).namelist()
    assert "warpdem/kernels/contact_forces.py" in names
    assert not any(n.startswith("kernels/") for n in names), "a top-level kernels package was packed"
    subprocess.run([sys.executable, "-m", "pip", "install", "--no-deps", "-q", "--target", str(target), str(wheel)],
                   check=True, capture_output=True)
    out = subprocess.run([sys.executable, "-c", PROBE], capture_output=True, text=True, cwd="/", check=True,
                         env={"PYTHONPATH": str(target), "PATH": "/usr/bin:/bin"})
    path, leaked = out.stdout.split()
    assert Path(path).resolve() == (target / "warpdem" / "kernels" / "__init__.py").resolve()
    assert leaked == "False"


def test_readme_settings_table_is_the_declared_one():
    # warpdem.scene.settings declares each [simulation] key once; the README shows that table.
    from warpdem.scene.settings import SETTINGS, readme_table

    readme = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    block = readme.split("<!-- settings-table: python -m warpdem.scene.settings -->\n", 1)[1]
    assert block.split("<!-- /settings-table -->", 1)[0] == readme_table()
    import inspect

    from warpdem import Simulation

    parameters = inspect.signature(Simulation).parameters
    for setting in SETTINGS:
        if setting.simulation:
            assert parameters[setting.name].kind is inspect.Parameter.KEYWORD_ONLY
            assert parameters[setting.name].default == setting.default, setting.name
