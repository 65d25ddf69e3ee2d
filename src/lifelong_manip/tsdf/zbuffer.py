"""Vector z-buffer writes for the splat renderer (numba intrinsics).

numba compiles the renderer's scalar loops well, but not a z-buffer write of
several neighbouring pixels as one vector operation: its SLP vectoriser is off
and a masked ``min`` loop compiles to a branch or a masked store per pixel.
:func:`splat_min4x4` and :func:`row_min8` emit that operation directly in LLVM
IR: load a row of four or eight float32 pixels, take the lane-wise minimum with
the splat's depths, store the row back whole. :func:`drain_depth8` and
:func:`store_fence` move a finished image to an output with non-temporal
stores. All can only be called from ``@njit`` code.

Depths of lanes past a splat's width, and of rows past its height, are
replaced by :data:`FAR`, so that the write leaves those pixels as they were;
the caller keeps three rows and eight pixels of slack after its image for
them. On x86-64 the minimum is the ``minps`` instruction itself; elsewhere, or
when numba compiles for another CPU (``NUMBA_CPU_NAME``), the portable
``llvm.minnum``, which adds a NaN check (the depths are never NaN).
"""

from __future__ import annotations

import numba
import numpy as np
from llvmlite import binding as _llvm
from llvmlite import ir
from numba import types
from numba.extending import intrinsic

__all__ = ["FAR", "drain_depth8", "row_min8", "splat_min4x4", "store_fence"]

FAR = np.float32(1e9)
"""Depth that never wins the minimum: what an empty pixel holds while rendering."""

_F32 = ir.FloatType()
_I32 = ir.IntType(32)


def _on_host_x86() -> bool:
    """Whether numba compiles for this machine (no ``NUMBA_CPU_NAME``) and it is x86-64."""
    return numba.config.CPU_NAME is None and _llvm.get_process_triple().startswith(
        ("x86_64", "amd64")
    )


def _min_function(width: int) -> str:
    """Name of the LLVM function that gives the lane-wise minimum of two float32 vectors."""
    if _on_host_x86():
        if width == 4:
            return "llvm.x86.sse.min.ps"
        if width == 8 and "+avx," in _llvm.get_host_cpu_features().flatten() + ",":
            return "llvm.x86.avx.min.ps.256"
    return f"llvm.minnum.v{width}f32"


def _broadcast(builder: ir.IRBuilder, value: ir.Value, width: int) -> ir.Value:
    """``value`` in every lane of a ``width``-vector."""
    vector = ir.VectorType(value.type, width)
    undef = ir.Constant(vector, ir.Undefined)
    first = builder.insert_element(undef, value, ir.Constant(_I32, 0))
    zeros = ir.Constant(ir.VectorType(_I32, width), [0] * width)
    return builder.shuffle_vector(first, undef, zeros)


def _row_depths(builder: ir.IRBuilder, z0: ir.Value, slope: ir.Value, count: ir.Value, width: int):
    """Lanes ``k``: ``z0 + k * slope`` for ``k < count`` (float32), else :data:`FAR`."""
    vector = ir.VectorType(_F32, width)
    lanes = ir.Constant(vector, [float(k) for k in range(width)])
    depths = builder.fadd(
        _broadcast(builder, z0, width), builder.fmul(lanes, _broadcast(builder, slope, width))
    )
    inside = builder.fcmp_ordered("<", lanes, _broadcast(builder, count, width))
    return builder.select(inside, depths, ir.Constant(vector, [float(FAR)] * width))


def _load(builder: ir.IRBuilder, data: ir.Value, index: ir.Value, width: int) -> ir.Value:
    """``width`` float32 from ``data[index:]`` (no alignment assumed)."""
    vector = ir.VectorType(_F32, width)
    return builder.load(builder.bitcast(builder.gep(data, [index]), vector.as_pointer()), align=4)


def _min_store(builder: ir.IRBuilder, data: ir.Value, index: ir.Value, depths: ir.Value) -> None:
    """``data[index : index + n] = min(data[index : index + n], depths)`` for an n-vector."""
    vector = depths.type
    name = _min_function(vector.count)
    module = builder.module
    minimum = module.globals.get(name) or ir.Function(
        module, ir.FunctionType(vector, [vector, vector]), name=name
    )
    old = _load(builder, data, index, vector.count)
    pointer = builder.bitcast(builder.gep(data, [index]), vector.as_pointer())
    builder.store(builder.call(minimum, [old, depths]), pointer, align=4)


def _is_float32_vector(arr: types.Type) -> bool:
    return isinstance(arr, types.Array) and arr.dtype == types.float32 and arr.ndim == 1


@intrinsic
def splat_min4x4(typingctx, buf, start, w, z0, g_c, g_r, n_c, n_r):
    """Z-buffer a splat of up to 4 x 4 pixels into a flat image (numba intrinsic).

    ``buf (n,) float32`` is the image, row-major with row length ``w`` (uint64),
    and the splat covers ``n_r`` rows of ``n_c`` pixels from flat index
    ``start`` (uint64), with depth ``z0 + dc * g_c + dr * g_r`` at offset
    ``(dr, dc)``; all of ``z0, g_c, g_r, n_c, n_r`` are float32 and ``n_c, n_r``
    in ``[0, 4]``, with ``n_c = 0`` whenever ``n_r = 0`` (the first row is masked
    by ``n_c`` alone). All four rows of four lanes are loaded and stored, with
    :data:`FAR` in the lanes outside the splat; no branch depends on its size.
    """
    if not _is_float32_vector(buf):
        return None
    sig = types.void(buf, start, w, z0, g_c, g_r, n_c, n_r)

    def codegen(context, builder, sig, args):
        image, index, width, depth, slope_c, slope_r, cols, rows = args
        data = context.make_array(sig.args[0])(context, builder, image).data
        vector = ir.VectorType(_F32, 4)
        far = ir.Constant(vector, [float(FAR)] * 4)
        row = _row_depths(builder, depth, slope_c, cols, 4)
        step = _broadcast(builder, slope_r, 4)
        rows_v = _broadcast(builder, rows, 4)
        for r in range(4):
            if r == 0:
                depths = row
            else:
                row = builder.fadd(row, step)
                index = builder.add(index, width)
                inside = builder.fcmp_ordered(">", rows_v, ir.Constant(vector, [float(r)] * 4))
                depths = builder.select(inside, row, far)
            _min_store(builder, data, index, depths)
        return context.get_dummy_value()

    return sig, codegen


@intrinsic
def row_min8(typingctx, buf, start, z0, g_c, count):
    """Z-buffer up to eight pixels of one splat row into a flat image (numba intrinsic).

    Pixel ``buf[start + k]`` (``start`` uint64) takes ``min(buf[start + k], z0 +
    k * g_c)`` (float32) for ``k < count`` (an integer) and is left as it was for
    ``count <= k < 8``; the eight pixels are loaded and stored as one vector.
    """
    if not _is_float32_vector(buf):
        return None
    sig = types.void(buf, start, z0, g_c, count)

    def codegen(context, builder, sig, args):
        image, index, depth, slope, n = args
        data = context.make_array(sig.args[0])(context, builder, image).data
        depths = _row_depths(builder, depth, slope, builder.sitofp(n, _F32), 8)
        _min_store(builder, data, index, depths)
        return context.get_dummy_value()

    return sig, codegen


@intrinsic
def drain_depth8(typingctx, dst, i, src, j, empty):
    """Move eight pixels from a scratch image to an output (numba intrinsic).

    ``dst[i : i + 8] = where(src[j : j + 8] < empty, src[j : j + 8], 0)``, then
    ``src[j : j + 8] =`` :data:`FAR` (empty again). The output is stored with a
    non-temporal hint, so that an output many times larger than the caches does
    not evict the renderer's working set; ``dst[i:]`` must be 32-byte aligned
    (``i``, ``j`` uint64; ``empty`` float32).
    """
    if not (_is_float32_vector(dst) and _is_float32_vector(src)):
        return None
    sig = types.void(dst, i, src, j, empty)

    def codegen(context, builder, sig, args):
        out, out_index, image, index, threshold = args
        out_data = context.make_array(sig.args[0])(context, builder, out).data
        data = context.make_array(sig.args[2])(context, builder, image).data
        vector = ir.VectorType(_F32, 8)
        depths = _load(builder, data, index, 8)
        inside = builder.fcmp_ordered("<", depths, _broadcast(builder, threshold, 8))
        kept = builder.select(inside, depths, ir.Constant(vector, [0.0] * 8))
        pointer = builder.bitcast(builder.gep(out_data, [out_index]), vector.as_pointer())
        store = builder.store(kept, pointer, align=32)
        store.set_metadata("nontemporal", builder.module.add_metadata([ir.Constant(_I32, 1)]))
        source = builder.bitcast(builder.gep(data, [index]), vector.as_pointer())
        builder.store(ir.Constant(vector, [float(FAR)] * 8), source, align=4)
        return context.get_dummy_value()

    return sig, codegen


@intrinsic
def store_fence(typingctx):
    """Order the non-temporal stores of :func:`drain_depth8` before any later store.

    Call it once after a thread's last streamed store, so that the output is
    complete when the thread hands it back (``sfence`` on x86-64, a sequentially
    consistent fence elsewhere).
    """
    sig = types.void()

    def codegen(context, builder, sig, args):
        if _on_host_x86():
            module = builder.module
            name = "llvm.x86.sse.sfence"
            fence = module.globals.get(name) or ir.Function(
                module, ir.FunctionType(ir.VoidType(), []), name=name
            )
            builder.call(fence, [])
        else:
            builder.fence("seq_cst")
        return context.get_dummy_value()

    return sig, codegen
