"""Which reading of the learning law reproduces the paper?  A measured table (docs/reproduction.md).

Runs the paper simulation (configs/paper_simulation.yaml) for each sensitivity variant of eq. (27),
each nominal-model coupling and each hidden-layer activation, and prints a Markdown table: PD-only
RMS error, trial-4 RMS error (and as % of PD only), the network's share in trial 4, whether the
error falls monotonically over trials 1-4 (2 % tolerance) and whether the issue's criteria are met.

    python tools/sensitivity_table.py [--trials 6] [--set key=value ...]
"""
from __future__ import annotations

import argparse
from pathlib import Path

from stack.config import load_config
from stack.runner import run_experiment

ROOT = Path(__file__).resolve().parents[1]

VARIANTS = [
    ("literal", "coupled", "sigmoid"),
    ("literal", "coupled", "tanh"),
    ("literal", "decoupled", "tanh"),
    ("one_step", "decoupled", "tanh"),
    ("window", "coupled", "tanh"),
    ("window", "decoupled", "sigmoid"),
    ("window", "decoupled", "tanh"),
    ("window_position", "decoupled", "sigmoid"),
    ("window_position", "decoupled", "tanh"),
]


def evaluate(summary: dict) -> dict:
    rms = [t["rms_position_error_deg"] for t in summary["trials"]]
    pd, t4 = rms[0], rms[min(4, len(rms) - 1)]
    monotone = all(rms[k + 1][j] <= 1.02 * rms[k][j] for j in range(2) for k in range(1, min(4, len(rms) - 1)))
    ratio = [t4[j] / pd[j] for j in range(2)]
    share = summary["trials"][min(4, len(rms) - 1)]["nn_effort_share"][0]
    met = monotone and all(r <= 0.2 for r in ratio) and share > 0.5 and not summary["faults"]
    return {"pd": pd, "t4": t4, "ratio": ratio, "monotone": monotone, "share": share, "met": met,
            "last": rms[-1]}


ROUGH_MODELS = {
    "inertia −30 %, K +30 %": ["controller.model_error.a1=-0.3", "controller.model_error.a2=-0.3",
                               "controller.model_error.a3=-0.3", "controller.model_error.torque_per_volt=[0.3, 0.3]"],
    "inertia +30 %, K −30 %": ["controller.model_error.a1=0.3", "controller.model_error.a2=0.3",
                               "controller.model_error.a3=0.3", "controller.model_error.torque_per_volt=[-0.3, -0.3]"],
    "mixed per joint": ["controller.model_error.a1=0.3", "controller.model_error.a2=-0.3",
                        "controller.model_error.a3=0.3", "controller.model_error.torque_per_volt=[-0.3, 0.3]"],
}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=6)
    ap.add_argument("--set", action="append", default=[])
    args = ap.parse_args()
    print("| sensitivity (eq. 27) | L̄ of the learning law | hidden activation | PD-only RMS [deg] | "
          f"trial 4 RMS [deg] (% of PD) | trial {args.trials} RMS [deg] | nn share j1, trial 4 | "
          "monotone 1-4 | criteria met |")
    print("|---|---|---|---|---|---|---|---|---|")
    passing: list[tuple[str, str, str, str]] = []
    for kind, coupling, activation in VARIANTS:
        cfg = load_config(ROOT / "configs" / "paper_simulation.yaml",
                          ["output.figures=false", f"controller.sensitivity.kind={kind}",
                           f"controller.model_coupling={coupling}", f"controller.network.activation={activation}",
                           *args.set])
        r = evaluate(run_experiment(cfg, trials=args.trials))
        name = kind + ("" if kind in ("literal", "one_step") else f" {cfg['controller']['sensitivity']['window_s']:g} s")
        print(f"| {name} | {coupling} | {activation} | {r['pd'][0]:.3f}, {r['pd'][1]:.3f} | "
              f"{r['t4'][0]:.3f}, {r['t4'][1]:.3f} ({100 * r['ratio'][0]:.0f} %, {100 * r['ratio'][1]:.0f} %) | "
              f"{r['last'][0]:.3f}, {r['last'][1]:.3f} | {r['share']:.2f} | {'yes' if r['monotone'] else 'no'} | "
              f"{'**yes**' if r['met'] else 'no'} |", flush=True)
        if r["met"]:
            passing.append((name, kind, coupling, activation))
    print("\nWith the learning law's model 30 % wrong (the variants that met the criteria):\n")
    print("| variant | model error | trial 4 RMS [deg] (% of PD) | monotone 1-4 | criteria met |")
    print("|---|---|---|---|---|")
    for name, kind, coupling, activation in passing:
        for label, overrides in ROUGH_MODELS.items():
            cfg = load_config(ROOT / "configs" / "paper_simulation.yaml",
                              ["output.figures=false", f"controller.sensitivity.kind={kind}",
                               f"controller.model_coupling={coupling}",
                               f"controller.network.activation={activation}", *overrides, *args.set])
            r = evaluate(run_experiment(cfg, trials=args.trials))
            print(f"| {name}, {coupling}, {activation} | {label} | {r['t4'][0]:.3f}, {r['t4'][1]:.3f} "
                  f"({100 * r['ratio'][0]:.0f} %, {100 * r['ratio'][1]:.0f} %) | "
                  f"{'yes' if r['monotone'] else 'no'} | {'**yes**' if r['met'] else 'no'} |", flush=True)


if __name__ == "__main__":
    main()
