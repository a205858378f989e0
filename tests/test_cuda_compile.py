"""Every kernel module compiles for CUDA (sm_90 PTX, through NVRTC), also on machines without a
GPU, so that CUDA-only code-generation errors show up in CI before a GPU run."""

import importlib

import pytest
import warp as wp

# The modules with kernels (the wp.func-only ones compile into these).
MODULES = ["contact_forces", "neighbor_list", "gear5", "verlet", "euler", "clock", "wall_motion", "diagnostics",
           "validation", "raycast", "float_mode"]


@pytest.mark.parametrize("name", MODULES)
def test_kernel_module_compiles_for_cuda(name, tmp_path):
    if not hasattr(wp, "compile_aot_module"):
        pytest.skip("this Warp has no ahead-of-time compilation")
    if not wp.is_cuda_available() and not _nvrtc_available():
        pytest.skip("no NVRTC in this Warp build")
    module = importlib.import_module(f"warpdem.kernels.{name}")
    wp.compile_aot_module(module, arch=90, module_dir=tmp_path, use_ptx=True)
    ptx = list(tmp_path.rglob("*.ptx"))
    assert ptx and all(p.stat().st_size > 0 for p in ptx)


def _nvrtc_available() -> bool:
    """Whether this Warp build can compile CUDA code here (NVRTC), with or without a GPU."""
    try:
        from warp._src import context
    except ImportError:  # Warp < 1.15 keeps it at the top level
        from warp import context
    runtime = context.runtime
    return bool(getattr(runtime, "is_cuda_enabled", False) and getattr(runtime, "nvrtc_supported_archs", None))
