"""Every kernel module compiles for CUDA (sm_90 PTX, through NVRTC), also on machines without a
GPU, so that CUDA-only code-generation errors show up in CI before a GPU run."""

import importlib

import pytest
import warp as wp

from helpers import nvrtc_available

# The modules with kernels (the wp.func-only ones compile into these).
MODULES = ["contact_forces", "cells", "history_stash", "list_check", "pair_list", "gear5", "verlet", "euler", "clock",
           "wall_motion", "diagnostics", "validation", "raycast", "float_mode", "reorder", "mesh_contact"]


@pytest.mark.parametrize("name", MODULES)
def test_kernel_module_compiles_for_cuda(name, tmp_path):
    if not hasattr(wp, "compile_aot_module"):
        pytest.skip("this Warp has no ahead-of-time compilation")
    if not wp.is_cuda_available() and not nvrtc_available():
        pytest.skip("no NVRTC in this Warp build")
    module = importlib.import_module(f"warpdem.kernels.{name}")
    wp.compile_aot_module(module, arch=90, module_dir=tmp_path, use_ptx=True)
    ptx = list(tmp_path.rglob("*.ptx"))
    assert ptx and all(p.stat().st_size > 0 for p in ptx)


@pytest.mark.parametrize("models", ["linear only", "every law"])
def test_contact_kernels_keep_two_blocks_per_multiprocessor(models, tmp_path):
    # The contact kernel is bound by its gathers and needs its occupancy: at 132 registers per
    # thread CUDA fit one 256-thread block per H100 multiprocessor instead of two and the stage
    # ran 1.6 times slower (docs/performance.md). ``__launch_bounds__(256, 2)`` holds it to 128;
    # this reads the register count NVRTC's cubin records (EIATTR_REGCOUNT in .nv.info), for the
    # variants of the linear law alone and of every law (``ContactModels``), each pair kernel
    # with and without its wall-sphere loop, and the analytic walls' kernel.
    if not hasattr(wp, "compile_aot_module"):
        pytest.skip("this Warp has no ahead-of-time compilation")
    if not wp.is_cuda_available() and not nvrtc_available():
        pytest.skip("no NVRTC in this Warp build")
    from warpdem.kernels import contact_forces
    from warpdem.kernels.contact_law import ALL_MODELS, LINEAR_ONLY

    chosen = LINEAR_ONLY if models == "linear only" else ALL_MODELS
    kernels = [contact_forces.particle_contact_kernel(chosen, walk) for walk in (True, False)]
    kernels.append(contact_forces.analytic_wall_kernel(chosen))
    registers = {}
    for k, kernel in enumerate(kernels):
        wp.compile_aot_module(kernel.module, arch=90, module_dir=tmp_path / str(k), use_ptx=False)
        (cubin,) = (tmp_path / str(k)).rglob("*.cubin")
        registers.update({name: count for name, count in _register_counts(cubin.read_bytes()).items()
                          if name.endswith("_cuda_kernel_forward")})
    assert len(registers) == 3, registers
    pair = [count for name, count in registers.items() if "particle_contact_forces" in name]
    assert len(pair) == 2 and max(pair) <= 65536 // (256 * contact_forces.CONTACT_BLOCKS_PER_SM), registers
    print(models, registers)


@pytest.mark.parametrize("models", ["linear only", "every law"])
def test_mesh_contact_kernel_compiles_for_cuda(models, tmp_path):
    # The mesh walls' contact kernel is made per scene's laws (kernels.mesh_contact.mesh_wall_kernel).
    if not hasattr(wp, "compile_aot_module"):
        pytest.skip("this Warp has no ahead-of-time compilation")
    if not wp.is_cuda_available() and not nvrtc_available():
        pytest.skip("no NVRTC in this Warp build")
    from warpdem.kernels.contact_law import ALL_MODELS, LINEAR_ONLY
    from warpdem.kernels.mesh_contact import mesh_wall_kernel

    kernel = mesh_wall_kernel(LINEAR_ONLY if models == "linear only" else ALL_MODELS)
    wp.compile_aot_module(kernel.module, arch=90, module_dir=tmp_path, use_ptx=True)
    assert [p for p in tmp_path.rglob("*.ptx") if p.stat().st_size > 0]


def _register_counts(elf: bytes) -> dict[str, int]:
    """{kernel symbol: registers per thread} from a CUDA cubin (ELF64)."""
    import struct

    section_offset, = struct.unpack_from("<Q", elf, 0x28)
    entry_size, count, names_index = struct.unpack_from("<HHH", elf, 0x3A)
    sections = [struct.unpack_from("<IIQQQQIIQQ", elf, section_offset + k * entry_size) for k in range(count)]

    def c_string(offset: int) -> str:
        return elf[offset:elf.index(b"\0", offset)].decode()

    names_at = sections[names_index][4]
    by_name = {c_string(names_at + s[0]): s for s in sections}
    symbols_at, symbols_size = by_name[".symtab"][4], by_name[".symtab"][5]
    strings_at = by_name[".strtab"][4]
    symbols = [c_string(strings_at + struct.unpack_from("<I", elf, symbols_at + 24 * k)[0])
               for k in range(symbols_size // 24)]
    info_at, info_size = by_name[".nv.info"][4], by_name[".nv.info"][5]
    counts, p = {}, info_at
    while p < info_at + info_size:
        form, attribute = elf[p], elf[p + 1]
        if form == 0x04:  # EIFMT_SVAL: a 16-bit size, then the value
            size, = struct.unpack_from("<H", elf, p + 2)
            if attribute == 0x2F:  # EIATTR_REGCOUNT: (symbol index, registers)
                symbol, registers = struct.unpack_from("<II", elf, p + 4)
                counts[symbols[symbol]] = registers
            p += 4 + size
        elif form == 0x03:  # EIFMT_HVAL: a 16-bit value
            p += 4
        else:  # EIFMT_NVAL: no value
            p += 2
    return counts
