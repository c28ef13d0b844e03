"""stack.vecmath: exp, tanh, sin/cos and the sigmoid as SIMD-friendly polynomials, against libm.

Measured bounds (ulp of the libm result): exp within 1, tanh within 2, sin and cos within 2 for
|x| up to 10⁵; NaN in gives NaN out; the limits (0 and inf for exp, ±1 for tanh) hold.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from stack import vecmath as vm
from stack.jit import njit


@njit
def _exp(x: np.ndarray, out: np.ndarray) -> None:
    for i in range(x.shape[0]):
        out[i] = vm.exp(x[i])


@njit
def _tanh(x: np.ndarray, out: np.ndarray) -> None:
    for i in range(x.shape[0]):
        out[i] = vm.tanh(x[i])


@njit
def _sigmoid(x: np.ndarray, out: np.ndarray) -> None:
    for i in range(x.shape[0]):
        out[i] = vm.sigmoid(x[i])


@njit
def _sincos(x: np.ndarray, s: np.ndarray, c: np.ndarray) -> None:
    for i in range(x.shape[0]):
        s[i], c[i] = vm.sincos(x[i])


def _ulps(got: np.ndarray, ref: np.ndarray) -> float:
    return float((np.abs(got - ref) / np.spacing(np.abs(ref))).max())


RNG = np.random.default_rng(0)


def test_exp_within_one_ulp_of_libm():
    x = np.concatenate([RNG.uniform(-708.0, 709.0, 200_000), RNG.uniform(-1.0, 1.0, 100_000),
                        RNG.uniform(-1e-8, 1e-8, 10_000), [0.0, -0.0, 1.0, -1.0, 709.7, -708.3]])
    out = np.empty_like(x)
    _exp(x, out)
    assert _ulps(out, np.exp(x)) <= 1.0


def test_tanh_within_two_ulp_of_libm():
    x = np.concatenate([RNG.uniform(-25.0, 25.0, 200_000), RNG.uniform(-0.6, 0.6, 200_000),
                        RNG.uniform(-1e-6, 1e-6, 10_000), [0.55, -0.55, 0.5499999999, 22.0, 1e-300]])
    out = np.empty_like(x)
    _tanh(x, out)
    ref = np.tanh(x)
    assert _ulps(out, ref) <= 2.0
    assert np.array_equal(np.signbit(out), np.signbit(ref))


def test_sin_and_cos_within_two_ulp_of_libm():
    k = RNG.integers(-60_000, 60_000, 50_000)
    x = np.concatenate([RNG.uniform(-10.0, 10.0, 200_000), RNG.uniform(-1e5, 1e5, 100_000),
                        k * (math.pi / 2) + RNG.uniform(-1e-3, 1e-3, k.size), [0.0, math.pi / 4, 1e-300]])
    s, c = np.empty_like(x), np.empty_like(x)
    _sincos(x, s, c)
    assert _ulps(s, np.sin(x)) <= 2.0 and _ulps(c, np.cos(x)) <= 2.0


def test_sigmoid_is_the_networks_logistic():
    z = np.concatenate([RNG.uniform(-40.0, 40.0, 100_000), [0.0, -0.0, 745.0, -745.0]])
    out = np.empty_like(z)
    _sigmoid(z, out)
    ref = np.where(z >= 0, 1.0 / (1.0 + np.exp(-np.abs(z))), np.exp(-np.abs(z)) / (1.0 + np.exp(-np.abs(z))))
    assert _ulps(out, ref) <= 2.0


@pytest.mark.parametrize("value, e, t", [(np.nan, np.nan, np.nan), (np.inf, np.inf, 1.0), (-np.inf, 0.0, -1.0),
                                         (800.0, np.inf, 1.0), (-800.0, 0.0, -1.0), (-0.0, 1.0, -0.0)])
def test_limits_and_nan(value, e, t):
    x = np.array([value])
    out = np.empty(1)
    _exp(x, out)
    np.testing.assert_array_equal(out, [e])
    _tanh(x, out)
    np.testing.assert_array_equal(out, [t])
    assert np.signbit(out[0]) == np.signbit(t)
    s, c = np.empty(1), np.empty(1)
    _sincos(x, s, c)
    if not np.isfinite(value):
        assert np.isnan(s[0]) and np.isnan(c[0])
