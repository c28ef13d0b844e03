"""The batch engine: B simulated robots and their controllers in one compiled kernel.

``stack.batch.kernel`` holds the compiled segment kernel (one robot's ticks; B robots in parallel),
``stack.batch.lanes`` the robot-inner kernel (B robots side by side in SIMD lanes, stage by stage),
``stack.batch.pack`` the struct-of-arrays state gathered from and given back to ordinary control
loops, ``stack.batch.engine`` the segment and trial drivers (``run_segments``, ``run_trials``,
and ``fused_segment``: the same kernel as the fused single-robot tick of ``ControlLoop``).
"""
