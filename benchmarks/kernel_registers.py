"""Registers per thread of the DEM kernels on a CUDA architecture, without a GPU.

Generates the CUDA source of one kernel variant of :mod:`pipeline.fault.kernels` (the
throughput benchmark's: float64, gravity, bonds, friction, damping, slot-major, one
material), compiles it to a cubin with Warp's NVRTC, and reads each kernel's register count
from the cubin's ``.nv.info`` attributes (``EIATTR_REGCOUNT``). With the registers, the
resident warps per SM at a block size follow (65536 registers an SM, allocated per warp in
units of 256). Prints one JSON object::

    python benchmarks/kernel_registers.py --arch 90 --block-dim 256

Uses Warp's module builder (``warp.context.ModuleBuilder``, ``warp.build.build_cuda``) as
they are in Warp 1.5.1, the version of the GPU machines; later Warp versions moved them.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import struct
import sys
import tempfile
from pathlib import Path

import warp as wp

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from pipeline.fault import kernels as K  # noqa: E402

EIATTR_REGCOUNT = 0x2F
EIFMT_SVAL = 0x04


def cubin_registers(data: bytes) -> dict[str, int]:
    """``{kernel symbol: registers}`` from the ``.nv.info`` sections of an ELF64 cubin."""
    shoff = struct.unpack_from("<Q", data, 0x28)[0]
    shentsize, shnum, shstrndx = struct.unpack_from("<HHH", data, 0x3A)
    sections = [struct.unpack_from("<IIQQQQIIQQ", data, shoff + k * shentsize) for k in range(shnum)]

    def cstring(offset: int) -> str:
        return data[offset : data.index(b"\0", offset)].decode()

    names = {cstring(sections[shstrndx][4] + sec[0]): sec for sec in sections}
    symtab = names[".symtab"]
    symstr = sections[symtab[6]]
    regs = {}
    for name, sec in names.items():
        if not name.startswith(".nv.info"):
            continue
        pos, end = sec[4], sec[4] + sec[5]
        while pos < end:
            fmt, attr = data[pos], data[pos + 1]
            if fmt == EIFMT_SVAL:  # 2-byte size, then the value
                size = struct.unpack_from("<H", data, pos + 2)[0]
                if attr == EIATTR_REGCOUNT:
                    symbol, count = struct.unpack_from("<II", data, pos + 4)
                    name_offset = struct.unpack_from("<I", data, symtab[4] + symbol * 24)[0]
                    regs[cstring(symstr[4] + name_offset)] = count
                pos += 4 + size
            elif fmt == 0x03:  # 2-byte value
                pos += 4
            elif fmt == 0x02:  # 1-byte value
                pos += 4
            elif fmt == 0x01:  # no value
                pos += 2
            else:
                break
    return regs


def resident_warps(registers: int, block_dim: int) -> int:
    """Warps per SM that ``registers`` a thread allow at ``block_dim`` threads a block (of 64)."""
    per_warp = -(-registers * 32 // 256) * 256
    warps_per_block = block_dim // 32
    blocks = 65536 // (per_warp * warps_per_block)
    return min(64, blocks * warps_per_block)


def main(argv: list[str] | None = None) -> int:
    """Compile the kernels and print their registers as one JSON object."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--arch", type=int, default=90, help="CUDA compute capability, e.g. 90 (H100/H200)")
    parser.add_argument("--block-dim", type=int, default=256)
    args = parser.parse_args(argv)
    wp.config.quiet = True
    wp.init()
    import warp.build
    from warp.context import ModuleBuilder

    K.make_kernels("float64", True, True, True, True, True, True)
    module = wp.get_module(K.__name__)
    options = dict(module.options, output_arch=args.arch)
    with tempfile.TemporaryDirectory() as tmp:
        source = os.path.join(tmp, "kernels.cu")
        Path(source).write_text(ModuleBuilder(module, options).codegen("cuda"))
        cubin = os.path.join(tmp, f"kernels.sm{args.arch}.cubin")
        warp.build.build_cuda(source, args.arch, cubin)
        regs = cubin_registers(Path(cubin).read_bytes())
    kernels = {}
    for symbol, count in regs.items():
        if symbol.endswith("_cuda_kernel_forward"):
            name = re.sub(r"^make_kernels__locals__", "", symbol).split("_cuda_kernel")[0].rsplit("_", 1)[0]
            kernels[name] = {"registers": count, "resident_warps_per_sm": resident_warps(count, args.block_dim)}
    print(json.dumps({"benchmark": "kernel_registers", "warp": wp.__version__, "arch": args.arch, "kernels": kernels}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
