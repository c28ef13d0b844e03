"""A single-writer ring buffer of loop rows in ``multiprocessing.shared_memory``.

Layout (float64 throughout, one block): a header of 8 slots - magic, capacity, width, joints,
count (rows written so far), period_s, 0, 0 - then ``capacity`` rows of ``width = 2 + 7·joints``:
``t``, the seven signals of ``stack.loop.SIGNALS`` per joint (rad, rad/s, V as recorded), and the
lateness of the tick's wake-up in seconds (0 in simulated time).  The writer stores the row, then
bumps ``count``; a reader copies the rows it wants and re-reads ``count`` to drop any row that was
overwritten meanwhile.  One writer (the loop), any number of readers (other processes).
"""
from __future__ import annotations

from multiprocessing import resource_tracker, shared_memory

import numpy as np

# = stack.loop.SIGNALS (a test checks it); not imported, so the view's process stays light (no numba)
SIGNALS = ("theta_d", "theta", "theta_dot_d", "theta_dot", "u_l", "u_n", "u")

MAGIC = 0x5E2F0571
HEADER = 8
_COUNT = 4


def width_of(joints: int) -> int:
    return 2 + len(SIGNALS) * joints


class Ring:
    """The ring over a shared-memory block; ``Ring.create`` (the loop) or ``Ring.attach`` (a view)."""

    def __init__(self, shm: shared_memory.SharedMemory, owner: bool) -> None:
        self.shm = shm
        self.owner = owner
        head = np.ndarray((HEADER,), dtype=np.float64, buffer=shm.buf)
        if int(head[0]) != MAGIC:
            raise ValueError(f"shared memory {shm.name!r} is not a servostack live ring")
        self.capacity, self.width, self.joints = int(head[1]), int(head[2]), int(head[3])
        self.period_s = float(head[5])
        self.header = head
        self.data = np.ndarray((self.capacity, self.width), dtype=np.float64, buffer=shm.buf,
                               offset=HEADER * 8)

    @classmethod
    def create(cls, joints: int, capacity: int = 8192, period_s: float = 0.001) -> "Ring":
        width = width_of(joints)
        shm = shared_memory.SharedMemory(create=True, size=8 * (HEADER + capacity * width))
        head = np.ndarray((HEADER,), dtype=np.float64, buffer=shm.buf)
        head[:] = [MAGIC, capacity, width, joints, 0, period_s, 0, 0]
        return cls(shm, owner=True)

    @classmethod
    def attach(cls, name: str) -> "Ring":
        shm = shared_memory.SharedMemory(name=name)
        # Python < 3.13 registers an attached block with the resource tracker, which would unlink it
        # when this (reader) process exits: the writer owns it
        try:
            resource_tracker.unregister(shm._name, "shared_memory")  # type: ignore[attr-defined]
        except Exception:
            pass
        return cls(shm, owner=False)

    @property
    def name(self) -> str:
        return self.shm.name

    @property
    def count(self) -> int:
        return int(self.header[_COUNT])

    def latest(self, rows: int) -> np.ndarray:
        """A copy of the newest ``rows`` rows, oldest first (fewer if fewer were written)."""
        end = self.count
        n = min(rows, end, self.capacity - 1)
        if n <= 0:
            return np.zeros((0, self.width))
        idx = np.arange(end - n, end) % self.capacity
        out = self.data[idx].copy()
        lost = self.count - end - (self.capacity - 1 - n)   # rows overwritten while copying
        return out[max(lost, 0):]

    def close(self) -> None:
        self.header = self.data = None  # type: ignore[assignment]
        self.shm.close()
        if self.owner:
            try:
                self.shm.unlink()
            except FileNotFoundError:
                pass
