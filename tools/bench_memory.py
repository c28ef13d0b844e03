"""Memory of a long run: RSS after 1,000 trials vs after 10 trials (issue 10: within 20 MB).

Each trial's record is written to its CSV as the trial ends and then dropped (``stack.runner``,
``stack.results.write_trial``), so the resident set should stay flat with the number of trials.
The benchmark runs one experiment of ``--trials`` short trials (``--trial-s`` seconds of the paper
trajectory each) into a temporary results folder and samples the RSS (``/proc/self/statm``) after
trial 10 and after the last trial.  As a reference measured in the same process, the same run is
repeated with a sink that holds every record in memory, as the runner did before (the growth it
would have); the machine is shared, so only the difference of the two matters.

    python tools/bench_memory.py                  # 1,000 trials of 0.5 s (500 ticks each)
    python tools/bench_memory.py --trials 200 --trial-s 2
"""
from __future__ import annotations

import argparse
import gc
import os
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from stack.config import load_config  # noqa: E402
from stack.runner import build_runner, execute  # noqa: E402

PAGE = os.sysconf("SC_PAGE_SIZE")


def rss_mb() -> float:
    with open("/proc/self/statm") as fh:
        return int(fh.read().split()[1]) * PAGE / 2 ** 20


def one_run(cfg: dict, trials: int, out: Path | None, hold: bool) -> dict:
    """Run ``trials`` learning trials; RSS after trial 10 and after the last one."""
    samples: dict[int, float] = {}
    held: list = []

    def progress(msg: str) -> None:
        if msg.startswith("trial "):
            k = int(msg.split()[1])
            if k in (10, trials):
                gc.collect()
                samples[k] = rss_mb()

    runner = build_runner(cfg, progress=progress)
    if hold:                        # the reference: every record kept, as before streaming
        keep = runner._keep

        def holding(rec) -> None:
            held.append(rec.record)
            keep(rec)
        runner._keep = holding      # type: ignore[method-assign]
    t0 = time.perf_counter()
    summary = execute(runner, trials, out)
    wall = time.perf_counter() - t0
    record_mb = runner.ticks_per_trial * (1 + 7 * runner.loop.n) * 8 / 2 ** 20
    return {"rss_10": samples[10], "rss_end": samples[trials], "growth_mb": samples[trials] - samples[10],
            "wall_s": wall, "record_mb": record_mb, "trials": len(summary["trials"])}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=1000)
    ap.add_argument("--trial-s", type=float, default=0.5, help="trajectory period = trial length [s]")
    ap.add_argument("--no-reference", action="store_true", help="skip the records-held reference run")
    args = ap.parse_args()
    cfg = load_config(ROOT / "configs" / "paper_simulation.yaml",
                      ["output.figures=false", "trials.lead_in_periods=0", f"trajectory.period_s={args.trial_s}",
                       "trajectory.amplitude_deg=[2, 2]"])
    with tempfile.TemporaryDirectory() as tmp:
        streamed = one_run(cfg, args.trials, Path(tmp) / "res", hold=False)
        files = len(os.listdir(Path(tmp) / "res"))
    print(f"machine: {os.cpu_count()} cores, load average {os.getloadavg()[0]:.1f} (shared: absolute times are noisy)")
    print(f"{args.trials} trials x {args.trial_s:g} s ({streamed['record_mb'] * 1024:.0f} kB of record each), "
          f"results streamed to {files} files in {streamed['wall_s']:.1f} s")
    print(f"streamed: RSS after trial 10 {streamed['rss_10']:.1f} MB, after trial {args.trials} "
          f"{streamed['rss_end']:.1f} MB: growth {streamed['growth_mb']:+.1f} MB (limit 20 MB)")
    if not args.no_reference:
        held = one_run(cfg, args.trials, None, hold=True)
        print(f"reference, every record held in memory: growth {held['growth_mb']:+.1f} MB "
              f"({held['growth_mb'] / max(args.trials - 10, 1) * 1024:.0f} kB per trial)")
    ok = streamed["growth_mb"] <= 20.0
    print("PASS" if ok else "FAIL", f"RSS growth 10 -> {args.trials} trials: {streamed['growth_mb']:+.1f} MB")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
