"""A live view of a running loop (``servostack run ... --live``): the halscope pattern.

The control loop writes every tick's row (t, θd, θ, θ̇d, θ̇, u_l, u_n, u per joint, and the
wake-up lateness) into a shared-memory ring buffer (:mod:`stack.live.ring`, allocated once,
written by one compiled kernel: no allocation per tick).  The view runs in another process
(:mod:`stack.live.server`): a small HTTP server on 127.0.0.1 that reads the ring and serves a page
drawing per-joint θd and θ, the error, u_l/u_n/u and the loop's lateness, updated a few times a
second.  The loop never waits for the view; a slow or absent browser cannot delay a tick.
"""


def attach(*args, **kwargs):
    """:func:`stack.live.session.attach` (imported on use: the view's process stays light)."""
    from stack.live.session import attach as _attach
    return _attach(*args, **kwargs)
