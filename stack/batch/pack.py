"""Struct-of-arrays state for the segment kernel, gathered from (and given back to) control loops.

Every robot of a batch is an ordinary :class:`stack.loop.ControlLoop` on its own in-process
:class:`drivers.sim.SimServoIO`, built from its own config by the ordinary code (so every
parameter - gains, seeds, initial weights, limits, trajectories - is derived exactly as for a
single run).  ``gather`` stacks the arrays the kernel reads and writes into one array per field
with a leading robot axis (for a single robot: views, no copy); ``scatter`` puts the results back
into each loop's own arrays and attributes, so everything that runs between segments (the trial
runner, the regression guard, saving weights, fault reports) works on the loop as always.

``unfusable(loop)`` says why a loop cannot run on the kernel (``None``: it can; ``ready(loop)``
whether its state lets the next segment run there): the kernel covers
the simulated AdeptOne closed-form plant or a compiled serial chain (URDF robots of any n, with the
nominal model of the same kind), the low-pass / backward-difference velocity estimator and the
paper's network controller (``controller.kind: nn``);
anything else (other drivers, estimators, controllers, a replaced method) runs the per-call path.
"""
from __future__ import annotations

from typing import Callable

import numpy as np

from drivers.sim.plant import ChainStepper
from drivers.sim.servo import SimServoIO
from stack.batch import kernel as K
from stack.controllers.neural import NeuralNetworkController
from stack.velocity import LowPassDifference

#: a closed-form robot's stand-ins for the serial-chain arguments (the kernel's types, no rows)
_NO_CHAIN_PLANT = (np.zeros((0, 3, 3)), np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0, dtype=np.bool_),
                   np.zeros(0), np.zeros((0, 3)), np.zeros((0, 3, 3)), np.zeros(0), np.zeros(3), np.zeros((12, 0)))
_NO_CHAIN_SCRATCH = (np.zeros((7, 0)), np.zeros((0, 3, 3)), np.zeros((0, 3)), np.zeros((0, 6)), np.zeros((0, 6)),
                     np.zeros((0, 6)), np.zeros(0), np.zeros((0, 3)), np.zeros((0, 3, 3)), np.zeros((2, 6)),
                     np.zeros((0, 0)), np.zeros((0, 0)), np.zeros(0))
_NO_CHAIN_MODEL = _NO_CHAIN_PLANT[:8] + (np.zeros(0),)
#: a serial-chain robot's stand-ins for the closed-form plant's arguments
_NO_PARAMS, _NO_WORK = np.zeros(3 + 2 * 12), np.zeros((6, 6))


def _plant_chain(L: object) -> tuple:
    """The plant's chain parameters as ``step_chain`` reads them (``ChainStepper.args``)."""
    stepper = L.io.plant._stepper
    return _NO_CHAIN_PLANT if stepper is None else stepper.args


def _chain_scratch(L: object) -> tuple:
    """``step_chain``'s work array and the chain kernels' scratch (the nominal model's too)."""
    stepper = L.io.plant._stepper
    return _NO_CHAIN_SCRATCH if stepper is None else (stepper.work, *stepper.scratch)


def _model_chain(L: object) -> tuple:
    """The nominal model's chain parameters and its ``inverse_inertia`` column scratch."""
    m = L.controller.model
    if m.closed_form:
        return _NO_CHAIN_MODEL
    c = m.model.chain
    return (*c.model_args(), c.col)


_PLANT_CHAIN = ("c_rot", "c_pos", "c_axis", "c_prismatic", "c_mass", "c_hvec", "c_ibar", "c_armature",
                "c_gravity", "c_pa")
_CHAIN_SCRATCH = ("c_work", "c_E", "c_r", "c_v", "c_a", "c_f", "c_cm", "c_ch", "c_cI", "c_F", "c_M", "c_L", "c_h")
_MODEL_CHAIN = ("m_rot", "m_pos", "m_axis", "m_prismatic", "m_mass", "m_hvec", "m_ibar", "m_armature", "m_col")


def _parts(names: tuple[str, ...], get: Callable[[object], tuple]) -> list[tuple[str, Callable, bool]]:
    """Fields read from the tuple ``get`` returns, one per name (read-only: not given back)."""
    return [(name, lambda L, i=i: get(L)[i], False) for i, name in enumerate(names)]


# the kernel's per-robot arguments, in its order, each with how to read it from a ControlLoop;
# STATE fields are written by the kernel and given back by ``scatter``
_FIELDS: list[tuple[str, Callable, bool]] = [
    ("params", lambda L: getattr(L.io.plant, "params", _NO_PARAMS), False),
    ("x", lambda L: L.io.plant.x, True),
    ("work", lambda L: getattr(L.io.plant, "_work", _NO_WORK), True),
    ("period", lambda L: L.io.plant.period_s, False),
    ("substeps", lambda L: L.io.plant.substeps, False),
    ("chain", lambda L: L.io.plant._stepper is not None, False),
    *_parts(_PLANT_CHAIN, _plant_chain),
    *_parts(_CHAIN_SCRATCH, _chain_scratch),
    ("counts_per_rad", lambda L: L.io.plant.counts_per_rad, False),
    ("plant_bits", lambda L: L.io.plant.counter_bits, False),
    ("noise", None, False),
    ("zero", None, False),
    ("clock", lambda L: np.array([float(L.io.plant.ticks), L._last_time]), True),
    ("dac", lambda L: np.array([L.io.dac.mid, L.io.dac.lsb, L.io.dac.lo_count, L.io.dac.hi_count],
                               dtype=np.float64), False),
    ("dac_counts", lambda L: L.io._dac_counts, True),
    ("volts", lambda L: L.io._volts, True),
    ("io_limit", lambda L: L.io._buffers().limit, False),
    ("command", lambda L: L.io._buffers().command, True),
    ("counts", lambda L: L.io._feedback.counts, True),
    ("enc_last", lambda L: L.encoder._last, True),
    ("enc_total", lambda L: L.encoder._total, True),
    ("enc_bits", lambda L: L.encoder.bits, False),
    ("rad_per_count", lambda L: L.encoder.rad_per_count, False),
    ("enc_offset", lambda L: L.encoder._offset, False),
    ("theta", lambda L: L.encoder.theta, True),
    ("fresh", None, False),
    ("none_fresh", None, False),
    ("stale", lambda L: L.encoder.stale, True),
    ("est_last", lambda L: L.estimator._last, True),
    ("est_age", lambda L: L.estimator._age, True),
    ("vel", lambda L: L.estimator.velocity, True),
    ("est", lambda L: np.array([L.estimator.tau, L.estimator._dt_cached, L.estimator._alpha]), True),
    ("qd", lambda L: L.qd, True),
    ("ad", lambda L: L.ad, True),
    ("e", lambda L: L.e, True),
    ("deg", lambda L: L.controller.pid.scale, False),
    ("gains", lambda L: L.controller.pid.gains, False),
    ("conditional", lambda L: L.controller.pid.conditional, False),
    ("integ", lambda L: L.controller.pid.integrator, True),
    ("saturated", lambda L: L.controller.pid.saturated, True),
    ("u_l", lambda L: L.controller.pid.output, True),
    ("mode", lambda L: L.controller.mode, False),
    ("in_scale", lambda L: L.controller.scale, False),
    ("xin", lambda L: L.controller.network.x, True),
    ("W", lambda L: L.controller.network.W, True),
    ("V", lambda L: L.controller.network.V, True),
    ("bipolar", lambda L: L.controller.network.bipolar, False),
    ("f", lambda L: L.controller.network.f, True),
    ("u_n", lambda L: L.controller.network.output, True),
    ("skind", lambda L: L.controller.sensitivity.kind, False),
    ("window_s", lambda L: L.controller.sensitivity.window_s, False),
    ("model", lambda L: L.controller.model.params, False),
    ("kconst", lambda L: L.controller.model.k, False),
    ("coupled", lambda L: L.controller.model.coupled, False),
    ("linv", lambda L: L.controller.model.out, True),
    *_parts(_MODEL_CHAIN, _model_chain),
    ("ring", lambda L: L.controller.sensitivity.ring, True),
    ("ring_state", lambda L: L.controller.sensitivity.ring_state, True),
    ("acc", lambda L: L.controller.sensitivity.acc, True),
    ("b", lambda L: L.controller.sensitivity.b, True),
    ("gamma", lambda L: L.controller.network.gamma, False),
    ("lam", lambda L: L.controller.network.lam, False),
    ("g", lambda L: L.controller.network._g, True),
    ("dv", lambda L: L.controller.network._delta, True),
    ("norm_max", lambda L: L.controller.norm_max, False),
    ("C", lambda L: L.controller.C, True),
    ("c_rate", lambda L: L.controller.c_rate, False),
    ("limits", lambda L: L.safety.limits, False),
    ("where", lambda L: L.safety.where, True),
    ("budget", lambda L: L.safety.nn_budget, False),
    ("volt_limit", lambda L: L.safety.volt_limit, False),
    ("dz_on", lambda L: L.deadzone.enabled, False),
    ("dz", lambda L: np.array([L.deadzone.right, L.deadzone.left, L.deadzone.slope_right,
                               L.deadzone.slope_left]), False),
    ("dz_delta", lambda L: L.deadzone.delta, False),
    ("u_sum", lambda L: L.u_sum, True),
    ("u", lambda L: L.u, True),
]
#: the fields that live in a loop's own arrays (a single robot's are passed as views, no copy)
_DERIVED = {"clock", "est", "dac", "dz"}
_SCALAR_TYPES = {"period": np.float64, "substeps": np.int64, "chain": np.bool_, "plant_bits": np.int64,
                 "enc_bits": np.int64,
                 "deg": np.float64, "conditional": np.bool_, "mode": np.int64, "bipolar": np.bool_,
                 "skind": np.int64, "window_s": np.float64, "lam": np.float64, "norm_max": np.float64, "c_rate": np.float64,
                 "coupled": np.bool_, "dz_on": np.bool_, "dz_delta": np.float64}
#: the kernel's leading arguments (per segment, not per loop state)
SEGMENT_ARGS = ("active", "ticks", "nn_output", "learning", "pos_d", "vel_d", "vel_cmp", "acc_d")
TAIL_ARGS = ("rec", "sums", "status")


def unfusable(loop: object) -> str | None:
    """Why ``loop`` cannot run on the compiled segment kernel, or None if it can."""
    io = getattr(loop, "io", None)
    if type(io) is not SimServoIO:
        return "the driver is not the in-process simulated servo"
    stepper = io.plant._stepper
    if not (stepper is None and loop.n == 2 or type(stepper) is ChainStepper):
        return "the simulated plant is neither the AdeptOne closed form nor a compiled serial chain"
    ctl = loop.controller
    if type(ctl) is not NeuralNetworkController or ctl.observes:
        return f"controller.kind {ctl.kind!r} (the kernel runs the paper's nn controller)"
    nominal_chain = getattr(ctl.model.model, "chain", None) is not None
    if not (ctl.model.closed_form if stepper is None else nominal_chain and ctl.model.model.joints == loop.n):
        return "the nominal model is not of the plant's kind (closed form, or a compiled serial chain)"
    if type(loop.estimator) is not LowPassDifference:
        return "controller.velocity.kind (the kernel runs lowpass and backward_difference)"
    replaced = [(obj, name) for obj, names in ((io, ("read", "write", "_read", "_write")),
                                                (io.plant, ("step", "read_counts")),
                                                (loop.encoder, ("update",)), (loop.estimator, ("update",)),
                                                (ctl, ("command", "adapt", "_command", "_adapt")),
                                                (loop.deadzone, ("apply",)), (io.dac, ("quantize",)))
                for name in names if name in vars(obj)]
    if replaced:
        return f"{type(replaced[0][0]).__name__}.{replaced[0][1]} is replaced on the instance"
    return None


def ready(loop: object) -> bool:
    """Whether a fusable loop's state lets the next segment run on the kernel: enabled, no fault
    latched or stop requested, no stale joint, no pacer or tap (those need the per-call tick)."""
    io = loop.io
    return (loop.fuse and loop.enabled and loop.tap is None and loop.stop_requested is None and io.enabled
            and io.latched_fault is None and not io._buffers().any_stale)


def signature(loop: object) -> tuple:
    """The shapes of a loop's state arrays: loops stack into one batch only if theirs are equal
    (the network's size, the sensitivity window's ring)."""
    return tuple(np.shape(get(loop)) for name, get, _s in _FIELDS if get is not None and name not in _SCALAR_TYPES)


def gather(loops: list, segments: list[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, bool, bool]],
           record: bool = True) -> dict[str, np.ndarray]:
    """The kernel's arguments for ``loops`` and one segment each: ``(pos, vel, vel_cmp, acc, nn_output,
    learning)``; one robot's state arrays are views into its loop (no copy)."""
    B = len(loops)
    n = loops[0].n
    ticks = np.array([s[0].shape[0] for s in segments], dtype=np.int64)
    T = int(ticks.max()) if B else 0
    args: dict[str, np.ndarray] = {"active": np.ones(B, dtype=np.bool_), "ticks": ticks,
                                   "nn_output": np.array([s[4] for s in segments], dtype=np.bool_),
                                   "learning": np.array([s[5] for s in segments], dtype=np.bool_)}
    for i, name in enumerate(("pos_d", "vel_d", "vel_cmp", "acc_d")):
        if B == 1:
            args[name] = np.ascontiguousarray(segments[0][i])[None]
        else:
            a = np.zeros((B, T, n))
            for r, s in enumerate(segments):
                a[r, :s[i].shape[0]] = s[i]
            args[name] = a
    noisy = [r for r, L in enumerate(loops) if L.io.plant.noise_counts > 0.0]
    noise = np.zeros((B, T if noisy else 0, n))
    rng_states = {}
    for r in noisy:
        plant = loops[r].io.plant
        rng_states[r] = plant._rng.bit_generator.state
        noise[r, :ticks[r]] = plant._rng.normal(0.0, plant.noise_counts, (int(ticks[r]), n))
    args["noise"] = noise
    args["zero"] = np.zeros(n)
    args["fresh"] = np.ones(n, dtype=np.bool_)
    args["none_fresh"] = np.zeros(n, dtype=np.bool_)
    for name, get, _state in _FIELDS:
        if get is None:
            continue
        values = [get(L) for L in loops]
        if name in _SCALAR_TYPES:
            args[name] = np.array(values, dtype=_SCALAR_TYPES[name])
        elif B == 1 and name not in _DERIVED:
            args[name] = values[0][None]
        else:
            args[name] = np.stack(values)
    args["rec"] = np.zeros((B, T if record else 0, 1 + 7 * n))
    args["sums"] = np.zeros((B, K.N_SUMS, n))
    args["status"] = np.zeros((B, 3), dtype=np.int64)
    args["_rng_states"] = rng_states          # type: ignore[assignment]
    return args


def kernel_args(args: dict[str, np.ndarray]) -> list[np.ndarray]:
    """The arrays in the kernel's argument order."""
    return ([args[k] for k in SEGMENT_ARGS] + [args[name] for name, _g, _s in _FIELDS]
            + [args[k] for k in TAIL_ARGS])


#: the kernel arguments shared by every robot (not indexed by robot)
_SHARED = {"zero", "fresh", "none_fresh"}


def robot_args(args: dict[str, np.ndarray], r: int) -> list:
    """``robot_segment``'s arguments for robot ``r`` of the batch (its rows of every array)."""
    names = SEGMENT_ARGS[1:] + tuple(name for name, _g, _s in _FIELDS) + TAIL_ARGS
    return [args[k] if k in _SHARED else args[k][r] for k in names]


def scatter(loops: list, args: dict[str, np.ndarray]) -> None:
    """Give the kernel's results back to each loop (arrays copied in place unless they are views;
    the plant's clock, the last feedback time and the estimator's cached coefficient)."""
    B = len(loops)
    for r, L in enumerate(loops):
        if B > 1:
            for name, get, state in _FIELDS:
                if state and name not in _DERIVED:
                    get(L)[...] = args[name][r]
        clock, est = args["clock"][r], args["est"][r]
        io = L.io
        io.plant.ticks = int(clock[K.CLK_TICKS])
        L._last_time = float(clock[K.CLK_LAST])
        L.estimator._dt_cached = float(est[K.EST_DT])
        L.estimator._alpha = float(est[K.EST_ALPHA])
        done = int(args["status"][r, K.ST_TICKS])
        faulted = bool(args["status"][r, K.ST_FAULT])
        if done or faulted:   # the ServoIO base's bookkeeping of the kernel's reads and writes
            buf = io._buffers()
            buf.last_time = io._feedback.time_s = float(clock[K.CLK_LAST])
            buf.wrote = not faulted          # a fault stops the tick between its read and its write
            io._feedback.fresh = buf.all_fresh
        if faulted and r in args["_rng_states"]:
            # the per-call path drew one noise sample per read: rewind to the reads done
            plant = io.plant
            plant._rng.bit_generator.state = args["_rng_states"][r]
            plant._rng.normal(0.0, plant.noise_counts, (done + 1, L.n))
