"""Figures analogous to the paper's Figs. 7-10 (matplotlib, optional: skipped when not installed).

* Fig. 7: planned joint trajectories vs PD only (trial 0), first and last learning trial;
* Fig. 8: the same for velocities;
* Figs. 9, 10: joint 1 and joint 2 inputs: (a) u, (b) u_l (PD), (c) u_n (network), for the PD-only,
  first and last learning trial.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from stack.metrics import columns


def write_figures(out: Path, trials: list, joints: int) -> list[str]:
    """Write the PNG figures into ``out``; returns their file names (empty without matplotlib)."""
    try:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return []
    pick = [trials[0]]
    if len(trials) > 1:
        pick.append(trials[1])
    if len(trials) > 2:
        pick.append(trials[-1])
    styles = [(":", 1.2), ("-", 0.8), ("-", 2.2)]
    labels = ["PD only (trial 0)", "first learning (trial 1)", f"learning trial {trials[-1].summary['trial']}"]
    data = [columns(t.record, joints) for t in pick]
    t0 = [d["t"] - d["t"][0] if len(d["t"]) else d["t"] for d in data]
    written = []

    def finish(fig, axes, title: str, fname: str) -> None:
        axes[0].legend(fontsize=7, loc="upper right")
        axes[-1].set_xlabel("time in trial [s]")
        fig.suptitle(title)
        fig.tight_layout()
        fig.savefig(out / fname, dpi=110)
        plt.close(fig)
        written.append(fname)

    def traces(ax, signal: str, j: int, scale) -> None:
        for d, t, (ls, lw), lab in zip(data, t0, styles, labels):
            ax.plot(t, scale(d[signal][:, j]), ls=ls, lw=lw, label=lab)
        ax.grid(alpha=0.3)

    for fig_no, (name, plan, unit) in enumerate([("positions", ("theta_d", "theta"), "deg"),
                                                  ("velocities", ("theta_dot_d", "theta_dot"), "deg/s")],
                                                 start=7):
        fig, axes = plt.subplots(joints, 1, figsize=(7, 2.6 * joints), sharex=True)
        axes = np.atleast_1d(axes)
        for j, ax in enumerate(axes):
            ax.plot(t0[-1], np.degrees(data[-1][plan[0]][:, j]), "k--", lw=1.0, label="planned")
            traces(ax, plan[1], j, np.degrees)
            ax.set_ylabel(f"joint {j + 1} [{unit}]")
        finish(fig, axes, f"Fig. {fig_no} analogue: planned joint {name} and tracking results",
               f"fig{fig_no}_{name}.png")
    for j in range(min(joints, 2)):
        fig, axes = plt.subplots(3, 1, figsize=(7, 7), sharex=True)
        for ax, sig, title in zip(axes, ("u", "u_l", "u_n"), ("(a) u = u_l + u_n", "(b) u_l (PD)",
                                                               "(c) u_n (network)")):
            traces(ax, sig, j, lambda a: a)
            ax.set_ylabel(f"{title} [V]")
        finish(fig, axes, f"Fig. {9 + j} analogue: control inputs of joint {j + 1}",
               f"fig{9 + j}_inputs_joint{j + 1}.png")
    return written
