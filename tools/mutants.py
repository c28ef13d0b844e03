"""Mutation check: apply deliberate bugs one at a time and show that the tests fail for each.

Every mutant is a textual patch (an exact snippet of one file and its replacement) applied to a
temporary copy of the tree, never to the working tree (one copy serves every mutant: the patched
file is restored, with its time stamp, after each, so numba's on-disk cache stays valid for the
files a mutant did not touch).  For each mutant the tool runs the mutant's
focused tests (a few test files of the default suite, or a short fault campaign) against that
copy and records which tests failed.  A mutant "survives" when they all pass: then the suite does
not guard what the mutant broke, and a test must be added.  Before the mutants, the same focused
tests run once on an unmutated copy (they must pass, or the table would mean nothing), and every
patch must apply exactly once (a patch that no longer matches the code is an error, not a kill).

    python tools/mutants.py                 # every mutant, focused tests; Markdown table on stdout
    python tools/mutants.py --only dac_lsb_doubled --keep
    python tools/mutants.py --list

Exit status 0 when every mutant is killed, 1 otherwise.  The table is in docs/testing.md.
"""
from __future__ import annotations

import argparse
import dataclasses
import difflib
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PYTEST = [sys.executable, "-m", "pytest", "-q", "-x", "-rf", "-p", "no:cacheprovider", "-p", "no:randomly"]


@dataclasses.dataclass(frozen=True)
class Mutant:
    """One deliberate bug: replace ``old`` (exactly once in ``path``) by ``new``."""

    name: str
    path: str
    old: str
    new: str
    tests: tuple[str, ...]                  # pytest targets, or ("campaign", args...) for the campaign
    what: str

    def command(self) -> list[str]:
        if self.tests and self.tests[0] == "campaign":
            return [sys.executable, "tools/fault_campaign.py", *self.tests[1:]]
        return [*PYTEST, *self.tests]


MUTANTS: tuple[Mutant, ...] = (
    Mutant("safe_stop_no_zero_volt_write", "stack/loop.py",
           "            if self.enabled:\n                self.io.write(self._zero)",
           "            if False:\n                self.io.write(self._zero)",
           ("tests/test_safety.py",),
           "the core's 0 V write on safe stop removed (only disable() left)"),
    Mutant("sensitivity_reset_removed", "stack/controllers/neural.py",
           "        self.sensitivity.reset()          # the sum of eq. (27) restarts with each trial\n",
           "        pass\n",
           ("tests/test_safety.py",),
           "the per-trial restart of the sensitivity sum (eq. 27) removed"),
    Mutant("dac_lsb_doubled", "drivers/dac.py",
           "        applied[j] = mid + counts[j] * lsb",
           "        applied[j] = mid + counts[j] * (2.0 * lsb)",
           ("tests/test_safety.py",),
           "the simulated D/A puts out twice the commanded voltage (LSB doubled)"),
    Mutant("servoio_clip_removed", "stack/servoio.py",
           "        out[j] = lim if v > lim else (-lim if v < -lim else v)",
           "        out[j] = v",
           ("tests/test_safety.py",),
           "ServoIO.write no longer clips to spec.volt_limit"),
    Mutant("loop_stale_prediction_removed", "stack/velocity.py",
           "            raw = (theta[j] - last[j]) / (age[j] + dt)",
           "            raw = (theta[j] - last[j]) / dt",
           ("tests/test_faults.py", "-k", "lost"),
           "a joint fresh again after stale ticks is differenced over one tick, not its age"),
    Mutant("loop_ignores_fresh", "stack/loop.py",
           "                fresh = fb.fresh if fb.fresh is not None else all_fresh\n",
           "                fresh = all_fresh\n",
           ("tests/test_faults.py", "-k", "lost"),
           "the loop differentiates held counts (ignores Feedback.fresh)"),
    Mutant("enable_clears_stop_request", "stack/loop.py",
           "        if self.stop_requested is not None and self.stop_requested.code == FaultCode.INTERRUPTED:\n"
           "            self.safe_stop(self.stop_requested)\n            return self.encoder.theta\n",
           "        self.stop_requested = None\n",
           ("tests/test_safety.py", "-k", "estop or stop_request"),
           "ControlLoop.enable() resets stop_requested (a signal during start-up is lost)"),
    Mutant("identify_direction_check_removed", "stack/identify.py",
           "                if self.against[j] >= self._direction_ticks:",
           "                if False:",
           ("tests/test_identify.py", "-k", "backwards"),
           "identify's direction check (speeding up against the voltage) removed"),
    Mutant("can_tick_echo_check_removed", "drivers/can/servo.py",
           "            if echo != expected:",
           "            if False:",
           ("tests/test_can_servo.py",),
           "the CAN driver accepts FEEDBACK whatever tick it echoes"),
    Mutant("can_drive_fault_bit_ignored", "drivers/can/servo.py",
           "            if status & STATUS_FAULT and self.fault is None:",
           "            if False:",
           ("campaign", "--runs", "6", "--can-share", "1", "--kinds", "can_estop"),
           "the CAN driver ignores the fault bit of the drive's FEEDBACK status"),
    Mutant("can_duplicate_feedback_accepted", "drivers/can/servo.py",
           "            if self._got_tick[joint] == self._tick:\n                counters[\"frames_duplicate\"] += 1\n"
           "                return\n",
           "",
           ("tests/test_can_servo.py",),
           "a second FEEDBACK for the same tick and node is taken (the last one wins)"),
    Mutant("deadzone_hard_switch", "stack/deadzone.py",
           "        phi = 0.5 * (1.0 + math.tanh(u[j] / delta))",
           "        phi = 1.0 if u[j] > 0.0 else 0.0",
           ("tests/test_deadzone.py",),
           "the dead-zone blend replaced by a hard sign switch"),
)


def tree_files(root: Path) -> list[str]:
    """The files of the working tree git knows of (tracked and untracked, not ignored)."""
    out = subprocess.run(["git", "ls-files", "-co", "--exclude-standard"], cwd=root, check=True,
                         capture_output=True, text=True).stdout
    return [line for line in out.splitlines() if line and (root / line).is_file()]


def copy_tree(root: Path, dest: Path) -> None:
    for rel in tree_files(root):
        target = dest / rel
        target.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(root / rel, target)


def apply(mutant: Mutant, tree: Path) -> str:
    """Patch the copy; returns the patch as a unified diff.  Raises if it does not apply once."""
    path = tree / mutant.path
    text = path.read_text(encoding="utf-8")
    found = text.count(mutant.old)
    if found != 1:
        raise RuntimeError(f"{mutant.name}: the patch matches {found} times in {mutant.path} (expected once)")
    new_text = text.replace(mutant.old, mutant.new)
    path.write_text(new_text, encoding="utf-8")
    return "".join(difflib.unified_diff(text.splitlines(True), new_text.splitlines(True),
                                        f"a/{mutant.path}", f"b/{mutant.path}", n=1))


def run(command: list[str], tree: Path) -> tuple[int, str]:
    env = {**os.environ, "PYTHONPATH": str(tree), "NUMBA_CACHE_DIR": str(tree / ".numba-cache"),
           "PYTHONDONTWRITEBYTECODE": "1"}
    proc = subprocess.run(command, cwd=tree, env=env, capture_output=True, text=True)
    return proc.returncode, proc.stdout + proc.stderr


def failing_tests(output: str) -> list[str]:
    names = re.findall(r"^FAILED (\S+)", output, flags=re.M)
    if not names and "FAILED" in output:                 # the campaign prints its failed runs
        names = [line.split(" ", 2)[1] if line.count(" ") else line
                 for line in output.splitlines() if line.startswith("FAILED")][:3]
    return names


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only", action="append", help="run only this mutant (repeatable)")
    ap.add_argument("--list", action="store_true", help="list the mutants and exit")
    ap.add_argument("--keep", action="store_true", help="keep the temporary trees")
    ap.add_argument("--no-baseline", action="store_true", help="skip the unmutated run")
    args = ap.parse_args(argv)
    mutants = [m for m in MUTANTS if not args.only or m.name in args.only]
    if args.list:
        for m in mutants:
            print(f"{m.name:36s} {m.path:28s} {m.what}")
        return 0
    work = Path(tempfile.mkdtemp(prefix="servostack-mutants-"))
    tree = work / "tree"
    copy_tree(ROOT, tree)
    if not args.no_baseline:
        targets = sorted({t for m in mutants for t in m.tests if t.startswith("tests/")})
        status, output = run([*PYTEST, *targets], tree)
        if status != 0:
            print(output[-3000:], file=sys.stderr)
            print(f"the unmutated tree fails its focused tests ({' '.join(targets)}): no table", file=sys.stderr)
            return 1
        print(f"unmutated tree: {' '.join(targets)} pass", file=sys.stderr)
    rows = ["| mutant | file | what it breaks | tests run | killed | failing tests (first) |",
            "|---|---|---|---|---|---|"]
    survived = []
    for m in mutants:
        original = work / "original"
        shutil.copy2(tree / m.path, original)
        try:
            diff = apply(m, tree)
            t0 = time.perf_counter()
            status, output = run(m.command(), tree)
        finally:
            shutil.copy2(original, tree / m.path)       # restored, time stamp included
        killed = status != 0
        fails = failing_tests(output)
        if killed and not fails:
            fails = [output.strip().splitlines()[-1] if output.strip() else f"exit {status}"]
        print(f"{m.name}: {'killed' if killed else 'SURVIVED'} in {time.perf_counter() - t0:.0f} s "
              f"({', '.join(fails[:2]) or '-'})\n{diff}", file=sys.stderr, flush=True)
        if not killed:
            survived.append(m.name)
        rows.append(f"| `{m.name}` | `{m.path}` | {m.what} | `{' '.join(m.tests)}` | "
                    f"{'yes' if killed else '**no**'} | {'<br>'.join(f'`{f}`' for f in fails[:2]) or '-'} |")
    if not args.keep:
        shutil.rmtree(work, ignore_errors=True)
    print("\n".join(rows))
    print(f"\n{len(mutants) - len(survived)} of {len(mutants)} mutants killed"
          + (f"; survived: {', '.join(survived)}" if survived else ""))
    return 0 if not survived else 1


if __name__ == "__main__":
    sys.exit(main())
