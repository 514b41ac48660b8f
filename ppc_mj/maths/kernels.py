"""Scalar compiled attitude maths shared by the loop's blocks and the compiled controllers: Z(q) of
eq. (19), quaternion to MRP on the continuous branch, a small rotation applied to a quaternion and the
rotation between two.
They follow ``attitude.py`` (the NumPy reference that the tests compare against) term by term. And the
buffers compiled code shares with Python: ``Layout`` declares one by name, ``flat``/``grid`` view its
regions."""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from enum import IntEnum
from typing import Any

import numba
import numpy as np
from llvmlite import ir
from numba import types
from numba.core import cgutils
from numba.extending import intrinsic

JIT = {"cache": True, "fastmath": False, "error_model": "numpy"}


@numba.njit(inline="always", **JIT)
def Z_entries(q0: float, q1: float, q2: float) -> tuple:
    """Z(q) of eq. (19), row-major entries."""
    d = (1.0 - (q0 * q0 + q1 * q1 + q2 * q2)) / 2.0
    return (0.5 * (d + q0 * q0), 0.5 * (q0 * q1 - q2), 0.5 * (q0 * q2 + q1),
            0.5 * (q1 * q0 + q2), 0.5 * (d + q1 * q1), 0.5 * (q1 * q2 - q0),
            0.5 * (q2 * q0 - q1), 0.5 * (q2 * q1 + q0), 0.5 * (d + q2 * q2))


@numba.njit(inline="always", **JIT)
def Z_inv_entries(z: tuple, q0: float, q1: float, q2: float) -> tuple:
    """Z^-1 = 16 Z^T / (1 + q.q)^2 from the entries of Z, row-major."""
    c = 16.0 / (1.0 + (q0 * q0 + q1 * q1 + q2 * q2)) ** 2
    return (c * z[0], c * z[3], c * z[6], c * z[1], c * z[4], c * z[7], c * z[2], c * z[5], c * z[8])


@numba.njit(inline="always", **JIT)
def mrp_near(qw: float, qx: float, qy: float, qz: float, r0: float, r1: float, r2: float) -> tuple:
    """Quaternion (wxyz) -> MRP, of the two (q and its shadow) the one nearer r (attitude.quat_to_mrp)."""
    nrm = math.sqrt(qw * qw + qx * qx + qy * qy + qz * qz)
    w = qw / nrm
    sign = 1.0 if w >= 0.0 else -1.0
    den = 1.0 + sign * w
    q0, q1, q2 = sign * (qx / nrm) / den, sign * (qy / nrm) / den, sign * (qz / nrm) / den
    qq = q0 * q0 + q1 * q1 + q2 * q2
    if qq != 0.0:  # the identity's shadow is at infinity
        o0, o1, o2 = -q0 / qq, -q1 / qq, -q2 / qq
        if (o0 - r0) ** 2 + (o1 - r1) ** 2 + (o2 - r2) ** 2 < (q0 - r0) ** 2 + (q1 - r1) ** 2 + (q2 - r2) ** 2:
            q0, q1, q2 = o0, o1, o2
    return q0, q1, q2


@numba.njit(inline="always", **JIT)
def rotate_small(qw: float, qx: float, qy: float, qz: float, r0: float, r1: float, r2: float) -> tuple:
    """quat * small_rotation(r): the attitude perturbed by the rotation vector r in the body frame."""
    angle = math.sqrt(r0 * r0 + r1 * r1 + r2 * r2)
    half = 0.5 * angle
    sc = math.sin(half) / angle if angle > 1e-12 else 0.5
    bw, b0, b1, b2 = math.cos(half), sc * r0, sc * r1, sc * r2
    return (qw * bw - (qx * b0 + qy * b1 + qz * b2),
            qw * b0 + bw * qx + (qy * b2 - qz * b1),
            qw * b1 + bw * qy + (qz * b0 - qx * b2),
            qw * b2 + bw * qz + (qx * b1 - qy * b0))


@numba.njit(inline="always", **JIT)
def rotation_between(aw: float, ax: float, ay: float, az: float, bw: float, bx: float, by: float,
                     bz: float) -> tuple:
    """The rotation vector of a^-1 (x) b (quaternions wxyz): the shortest rotation taking attitude a to b,
    in a's body frame."""
    ew = aw * bw + (ax * bx + ay * by + az * bz)
    ex = aw * bx - bw * ax - (ay * bz - az * by)
    ey = aw * by - bw * ay - (az * bx - ax * bz)
    ez = aw * bz - bw * az - (ax * by - ay * bx)
    if ew < 0.0:
        ew, ex, ey, ez = -ew, -ex, -ey, -ez
    vn = math.sqrt(ex * ex + ey * ey + ez * ez)
    f = 2.0 * math.atan2(vn, ew) / vn if vn > 1e-300 else 2.0
    return f * ex, f * ey, f * ez


@intrinsic
def pointer(typingctx: Any, address: Any) -> Any:
    """The integer ``address`` as a void pointer (for ``numba.carray``)."""
    def codegen(context: Any, builder: Any, signature: Any, args: Any) -> Any:
        return builder.inttoptr(args[0], cgutils.voidptr_t)
    return types.voidptr(address), codegen


@intrinsic
def cycles(typingctx: Any) -> Any:
    """The processor's time-stamp counter (LLVM's readcyclecounter): a clock read in a few nanoseconds."""
    def codegen(context: Any, builder: Any, signature: Any, args: Any) -> Any:
        fn = cgutils.get_or_insert_function(builder.module, ir.FunctionType(ir.IntType(64), []),
                                            "llvm.readcyclecounter")
        return builder.call(fn, [])
    return types.int64(), codegen


@numba.njit(**JIT)
def cycle_count() -> int:
    """``cycles()`` from Python."""
    return cycles()


@numba.njit(**JIT)
def region(buf: Any, o: int, rows: int, cols: int) -> Any:
    """The (rows, cols) region of the float64 buffer ``buf`` at offset o, as a view. Built from the address:
    a slice and reshape costs ~40 ns a view, and a control period takes some thirty; the bounds are those
    of the caller's layout."""
    return numba.carray(pointer(buf.ctypes.data + 8 * o), (rows, cols), np.float64)


@numba.njit(inline="always", **JIT)
def flat(buf: Any, key: int, size: int, block: int = 0) -> Any:
    """The ``block``-th run of ``size`` entries of the region whose offset is at header index ``key`` of the
    float64 buffer ``buf`` (a ``Layout``'s), as a view."""
    o = buf.view(np.int64)[key] + size * block
    return buf[o:o + size]


@numba.njit(inline="always", **JIT)
def grid(buf: Any, key: int, rows: int, cols: int, block: int = 0) -> Any:
    """The ``block``-th (rows, cols) block of the region whose offset is at header index ``key`` of the
    float64 buffer ``buf`` (a ``Layout``'s), as a view."""
    return region(buf, buf.view(np.int64)[key] + rows * cols * block, rows, cols)


@numba.njit(**JIT)
def nearer_branch_into(q: np.ndarray, other: np.ndarray, identity: np.ndarray, reference: np.ndarray,
                       out: np.ndarray) -> None:
    """Row by row along a sequence (R, N, 3): of each MRP q and its shadow ``other``, the one nearer the
    row before (the first row: nearer ``reference``), never the identity's shadow; as
    ``attitude.quat_to_mrp`` chooses for one row."""
    for k in range(q.shape[0]):
        for i in range(q.shape[1]):
            if k == 0:
                r0, r1, r2 = reference[i, 0], reference[i, 1], reference[i, 2]
            else:
                r0, r1, r2 = out[k - 1, i, 0], out[k - 1, i, 1], out[k - 1, i, 2]
            a0, a1, a2 = other[k, i, 0] - r0, other[k, i, 1] - r1, other[k, i, 2] - r2
            b0, b1, b2 = q[k, i, 0] - r0, q[k, i, 1] - r1, q[k, i, 2] - r2
            closer = not identity[k, i] and a0 * a0 + a1 * a1 + a2 * a2 < b0 * b0 + b1 * b1 + b2 * b2
            src = other if closer else q
            out[k, i, 0], out[k, i, 1], out[k, i, 2] = src[k, i, 0], src[k, i, 1], src[k, i, 2]


class Layout:
    """A float64 buffer shared with compiled code, declared once by name. Its head, viewed as int64, holds
    ``scalars`` (header fields), then one offset slot per region of ``regions`` (name -> size as a function
    of the run's dimensions) and per table of ``tables`` (regions sized only per chunk, placed by their
    owner); the regions follow the head in declaration order. ``index`` is the IntEnum of header indices
    that compiled code reads as constants."""

    def __init__(self, name: str, scalars: tuple[str, ...], regions: Mapping[str, Callable[[Any], int]],
                 tables: tuple[str, ...] = ()) -> None:
        names = (*scalars, *regions, *tables)
        self.index = IntEnum(name, [(key, i) for i, key in enumerate(names)])
        self.regions, self.header = dict(regions), len(names)

    def allocate(self, dims: Any) -> np.ndarray:
        """A zeroed buffer for ``dims`` with every region's offset written into its head."""
        sizes = [size(dims) for size in self.regions.values()]
        L = np.zeros(self.header + sum(sizes))
        h = L.view(np.int64)
        h[[self.index[key] for key in self.regions]] = self.header + np.concatenate([[0], np.cumsum(sizes)[:-1]])
        return L

    def view(self, buf: np.ndarray, key: str, shape: tuple[int, ...] | int) -> np.ndarray:
        """The region ``key`` of ``buf`` as a view of ``shape``."""
        o = int(buf.view(np.int64)[self.index[key]])
        return buf[o:o + int(np.prod(shape))].reshape(shape)
