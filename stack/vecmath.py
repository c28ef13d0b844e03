"""exp, tanh, sin/cos and the logistic sigmoid as polynomials that LLVM can put in SIMD lanes.

numba has no vector math library here (``numba -s``: "SVML Operational: False"), so a loop that
calls ``math.exp``, ``math.tanh``, ``math.sin`` or ``math.cos`` calls the scalar libm once per
element and LLVM does not vectorise it.  These functions are straight-line arithmetic on one
float (``inline='always'``, scalar arguments only: an array passed to an inlined function keeps
the loop scalar), so a loop over robots that uses them runs 4 robots per AVX2 instruction
(``stack.batch.lanes``).

They are servostack's one implementation of these functions on every path the lanes cover: the
simulated AdeptOne plant (``drivers.sim.plant``), its model's L̄⁻¹ (``stack.robot.adeptone``), the
network (``stack.network``) and the dead-zone compensation (``stack.deadzone``) call them on the
per-call tick, the fused tick and the lanes alike, so the batch engine's robots are single runs bit
for bit.  (When only the lanes had them, a lightly damped learning point of a sweep amplified their
last-bit differences to O(1) within one trial.)  Other controllers (computed torque, Slotine-Li) and
the URDF chain keep libm.  Their last digits are not libm's:

* ``exp``: Cody-Waite reduction x = k ln2 + r, |r| <= ln2/2, then 1 + (r + r² T(r)) with T the
  Taylor polynomial to r^11 (Estrin's scheme, fused multiply-adds), times 2^k built from its bits;
  within 1 ulp of libm (measured on 3·10⁶ points, ``tests/test_vecmath.py``);
* ``tanh``: a + a³ P(a²) on |x| < 0.55 (P a degree-11 Chebyshev fit of (tanh a − a)/a³, error
  2·10⁻¹⁹; fitted with mpmath), 1 − 2/(e^{2a} + 1) below 22, ±1 above; within 2 ulp of libm;
* ``sincos``: x = k π/2 + r with π/2 in three parts (fdlibm's pio2_1, pio2_2, pio2_3), Taylor
  polynomials to r^19 (sin) and r^18 (cos, with fdlibm's 1 − z/2 correction) on |r| <= π/4, the
  quadrant by selects; within 2 ulp of libm for |x| up to 10⁵ (for larger |x| the error grows
  like |x|·2⁻⁵², below the angle's own rounding);
* ``sigmoid``: 1/(1 + e^{−z}) (e^z/(1 + e^z) for z < 0, which cannot overflow), with one ``exp``.

NaN in gives NaN out.  With ``SERVOSTACK_NO_JIT=1`` the fused multiply-add is a plain a·b + c
(Python 3.11 has no math.fma), so the last digits differ from the compiled ones.
"""
from __future__ import annotations

import math
import os

import numpy as np

from stack.jit import njit

_INLINE = {"inline": "always", "error_model": "numpy"}

if os.environ.get("SERVOSTACK_NO_JIT"):
    def fma(a: float, b: float, c: float) -> float:
        return a * b + c

    def _pow2(k: int) -> float:
        return math.ldexp(1.0, int(k))
else:
    from llvmlite import ir
    from numba import types
    from numba.extending import intrinsic

    @intrinsic
    def fma(typingctx, a, b, c):  # type: ignore[no-untyped-def]
        """a·b + c rounded once (LLVM's llvm.fma: one vfmadd instruction per lane)."""
        sig = types.float64(types.float64, types.float64, types.float64)

        def codegen(context, builder, signature, args):  # type: ignore[no-untyped-def]
            d = ir.DoubleType()
            fn = builder.module.declare_intrinsic("llvm.fma", [d], ir.FunctionType(d, [d, d, d]))
            return builder.call(fn, args)
        return sig, codegen

    @intrinsic
    def _pow2(typingctx, k):  # type: ignore[no-untyped-def]
        """2^k for -1022 <= k <= 1023, from its IEEE 754 bits ((k + 1023) << 52)."""
        sig = types.float64(types.int64)

        def codegen(context, builder, signature, args):  # type: ignore[no-untyped-def]
            i64 = ir.IntType(64)
            biased = builder.shl(builder.add(args[0], ir.Constant(i64, 1023)), ir.Constant(i64, 52))
            return builder.bitcast(biased, ir.DoubleType())
        return sig, codegen

_INV_LN2 = 1.4426950408889634
_LN2_HI = 6.93147180369123816490e-01        # fdlibm's ln2_hi (its low 32 bits are 0: k·ln2_hi is exact)
_LN2_LO = 1.90821492927058770002e-10
_E = tuple(1.0 / math.factorial(i) for i in range(14))

# P(s) with tanh(a) = a + a³ P(a²) on [0, 0.55]: a degree-11 Chebyshev fit (mpmath.chebyfit, 50
# digits), highest power first; the last two are -1/3 and 2/15 to the digit
_TANH = (7.874274345344419e-06, -3.372080112046316e-05, 9.455133052924858e-05, -0.0002384727248015252,
         0.0005899052969492733, -0.001455819097151351, 0.0035921267699626346, -0.0088632354631468,
         0.021869488534073906, -0.05396825396822037, 0.1333333333333331, -0.3333333333333333)

_PIO2_1 = 1.57079632673412561417e+00        # fdlibm's pi/2 in three parts of 33 bits each
_PIO2_2 = 6.07710050630396597660e-11
_PIO2_3 = 2.02226624871116645580e-21
_TWO_OVER_PI = 6.36619772367581382433e-01
_SIN = tuple((-1.0) ** i / math.factorial(2 * i + 1) for i in range(10))
_COS = tuple((-1.0) ** i / math.factorial(2 * i) for i in range(10))


@njit(**_INLINE)
def exp(x: float) -> float:
    """e^x (module docstring); 0 below -745.2, inf above 709.8, NaN for NaN."""
    xc = min(max(x, -746.0), 710.0)
    k = math.floor(xc * _INV_LN2 + 0.5)
    r = fma(-k, _LN2_LO, fma(-k, _LN2_HI, xc))
    r2 = r * r
    r4 = r2 * r2
    r8 = r4 * r4
    t23 = fma(_E[3], r, _E[2])
    t45 = fma(_E[5], r, _E[4])
    t67 = fma(_E[7], r, _E[6])
    t89 = fma(_E[9], r, _E[8])
    tab = fma(_E[11], r, _E[10])
    tcd = fma(_E[13], r, _E[12])
    t29 = fma(fma(t89, r2, t67), r4, fma(t45, r2, t23))
    p = 1.0 + fma(r2, fma(fma(tcd, r2, tab), r8, t29), r)
    ki = np.int64(k)
    k1 = ki >> 1                 # 2^k as 2^(k/2) 2^(k - k/2): each factor a normal number
    y = p * _pow2(k1) * _pow2(ki - k1)
    return x if x != x else y


@njit(**_INLINE)
def tanh(x: float) -> float:
    """tanh x (module docstring)."""
    a = abs(x)
    if a < 0.55:
        s = a * a
        s2 = s * s
        s4 = s2 * s2
        q03 = fma(fma(_TANH[8], s, _TANH[9]), s2, fma(_TANH[10], s, _TANH[11]))
        q47 = fma(fma(_TANH[4], s, _TANH[5]), s2, fma(_TANH[6], s, _TANH[7]))
        q8b = fma(fma(_TANH[0], s, _TANH[1]), s2, fma(_TANH[2], s, _TANH[3]))
        t = fma(a * s, fma(q8b, s4 * s4, fma(q47, s4, q03)), a)
    elif a < 22.0:
        t = 1.0 - 2.0 / (exp(2.0 * a) + 1.0)
    elif a >= 22.0:
        t = 1.0
    else:                        # NaN
        t = x
    return math.copysign(t, x)


@njit(**_INLINE)
def sincos(x: float) -> tuple[float, float]:
    """(sin x, cos x) (module docstring)."""
    k = math.floor(x * _TWO_OVER_PI + 0.5)
    r = ((x - k * _PIO2_1) - k * _PIO2_2) - k * _PIO2_3
    z = r * r
    z2 = z * z
    z4 = z2 * z2
    s14 = fma(fma(_SIN[4], z, _SIN[3]), z2, fma(_SIN[2], z, _SIN[1]))
    s58 = fma(fma(_SIN[8], z, _SIN[7]), z2, fma(_SIN[6], z, _SIN[5]))
    s = fma(r * z, fma(_SIN[9] * z4, z4, fma(s58, z4, s14)), r)
    c25 = fma(fma(_COS[5], z, _COS[4]), z2, fma(_COS[3], z, _COS[2]))
    c69 = fma(fma(_COS[9], z, _COS[8]), z2, fma(_COS[7], z, _COS[6]))
    hz = 0.5 * z
    w = 1.0 - hz
    c = w + (((1.0 - w) - hz) + z2 * fma(c69, z4, c25))
    q = k - 4.0 * math.floor(k * 0.25)           # the quadrant, 0..3 (NaN for NaN or inf)
    sn = s if q == 0.0 else (c if q == 1.0 else (-s if q == 2.0 else -c))
    cs = c if q == 0.0 else (-s if q == 1.0 else (-c if q == 2.0 else s))
    return sn, cs


@njit(**_INLINE)
def sigmoid(z: float) -> float:
    """The logistic 1/(1 + e^−z) (e^z/(1 + e^z) for z < 0): the network's hidden layer, eq. (10)."""
    ez = exp(-abs(z))
    return 1.0 / (1.0 + ez) if z >= 0.0 else ez / (1.0 + ez)
