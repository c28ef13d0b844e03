"""Mutation check: apply deliberate bugs one at a time and show that the tests fail for each.

Every mutant is a textual patch (an exact snippet of one file and its replacement) applied to a
temporary copy of the tree, never to the working tree (one copy per job serves its mutants: the
patched file is restored, with its time stamp, after each, so numba's on-disk cache stays valid for
the files a mutant did not touch).  For each mutant the tool runs the mutant's focused tests (the
test files of the default suite that guard what it breaks, named in the table, or a short fault
campaign) against that copy and records which tests failed.  A mutant "survives" when they all
pass: then the suite does not guard what the mutant broke, and a test must be added.  Before the
mutants, the same focused tests run once on an unmutated copy (they must pass, or the table would
mean nothing).  A patch that no longer matches the code exactly once is reported as "patch does not
apply" (never counted as killed) and the tool goes on with the next mutant.

    python tools/mutants.py --jobs 2 --docs  # every mutant; the table on stdout and into docs/testing.md
    python tools/mutants.py --only dac_lsb_doubled --keep
    python tools/mutants.py --list

Exit status 0 when every mutant is killed; 1 when one survived or its patch does not apply (or the
unmutated tree fails its focused tests).
"""
from __future__ import annotations

import argparse
import concurrent.futures
import dataclasses
import difflib
import os
import queue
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
    # ------------------------------------------------------------------ the core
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
    Mutant("identify_velocity_limit_removed", "stack/identify.py",
           "            if abs(w) > lim[VEL_MAX, j]:",
           "            if False:",
           ("tests/test_identify.py", "-k", "velocity_limit"),
           "identify's velocity limit removed"),
    Mutant("identify_following_error_removed", "stack/identify.py",
           "                if abs(err) > lim[FE_MIN, j] + lim[FE_PER_SPEED, j] * abs(self.ref_vel[j]):",
           "                if False:",
           ("tests/test_identify.py", "-k", "following"),
           "identify's following-error check removed"),
    Mutant("identify_gravity_feed_forward_removed", "stack/identify.py",
           "        self.loaded = carries_gravity(self.model)",
           "        self.loaded = False",
           ("tests/test_identify.py", "-k", "gravity_loaded_arm and not backwards"),
           "identify treats a gravity-loaded arm as horizontal (no feed-forward of its weight)"),
    Mutant("identify_gravity_band_allowance_removed", "stack/identify.py",
           "(GRAVITY_BAND_ALLOWANCE_V if self.loaded else 0.0)",
           "0.0",
           ("tests/test_identify.py", "-k", "wide-band"),
           "identify's direction check under gravity without the dead band's allowance"),
    Mutant("identify_friction_band_width_removed", "stack/identify.py",
           "    if varies:\n        columns.append(positive)",
           "    varies = False\n    if varies:\n        columns.append(positive)",
           ("tests/test_identify.py", "-k", "six_axis"),
           "the friction fit ignores a command that changes sign within one direction (under gravity)"),
    Mutant("deadzone_hard_switch", "stack/deadzone.py",
           "        phi = 0.5 * (1.0 + vm.tanh(u[j] / delta))",
           "        phi = 1.0 if u[j] > 0.0 else 0.0",
           ("tests/test_deadzone.py",),
           "the dead-zone blend replaced by a hard sign switch"),
    # ------------------------------------------------------------------ the CAN driver (host side)
    Mutant("can_tick_echo_check_removed", "drivers/can/servo.py",
           "            if echo != expected:",
           "            if False:",
           ("tests/test_can_servo.py",),
           "the CAN driver accepts FEEDBACK whatever tick it echoes"),
    Mutant("can_drive_fault_bit_ignored", "drivers/can/servo.py",
           "        if state == DriveState.FAULT or status & STATUS_FAULT:\n",
           "        if state == DriveState.FAULT or status & STATUS_FAULT:\n            return\n",
           ("tests/test_can_spoofing.py",),
           "the CAN driver ignores the drive's FAULT state and fault bit (FEEDBACK status, heartbeat)"),
    Mutant("can_duplicate_feedback_accepted", "drivers/can/servo.py",
           "            if seen[slot] == echo:                 # this tick's feedback from this node, again\n",
           "            if False:\n",
           ("tests/test_can_spoofing.py",),
           "a second FEEDBACK for the same tick and node is taken (the first or last one wins)"),
    Mutant("can_stale_watchdog_reply_accepted", "drivers/can/servo.py",
           "        if expect is None or expect[0] != awaited or fields[\"Seq\"] != expect[1]:",
           "        if expect is None or expect[0] != awaited:",
           ("tests/test_can_spoofing.py",),
           "a WATCHDOG/CONFIG reply is taken whatever sequence number it carries (a second sender answers first)"),
    Mutant("can_any_cause_answers_enable", "drivers/can/servo.py",
           "                if cause in expect[2] and (expect[1] < 0 or expect[1] == owner):",
           "                if expect[1] < 0 or expect[1] == owner:",
           ("tests/test_can_spoofing.py",),
           "a heartbeat with this controller's token answers ENABLE whatever its cause (a late DISABLE answer)"),
    Mutant("can_enable_ignores_drive_fault", "drivers/can/servo.py",
           "            if self._drive_state[joint] is DriveState.FAULT:\n                code = self._drive_fault[joint]\n",
           "            if False:\n                code = self._drive_fault[joint]\n",
           ("tests/test_can_spoofing.py",),
           "enable() no longer refuses (FaultLatched) a drive that is in FAULT"),
    Mutant("can_foreign_sync_ignored", "drivers/can/servo.py",
           "            self._fault(Fault(FaultCode.PROTOCOL, None, \"a second SYNC source on the bus\"))",
           "            pass",
           ("tests/test_can_spoofing.py",),
           "the CAN driver does not fault on a SYNC it did not send"),
    # ------------------------------------------------------------------ the simulated drive (drive side)
    Mutant("drive_voltage_clip_removed", "drivers/can/simdrive.py",
           "            counts = min(limits.hi_count[joint], max(limits.lo_count[joint], counts))    # 0x6072\n",
           "            pass\n",
           ("tests/test_can_simdrive.py",),
           "the simulated drive applies a COMMAND above its own voltage limit (reported, not clipped)"),
    Mutant("drive_owner_check_removed", "drivers/can/simdrive.py",
           "        if self.state[joint] is not DriveState.ENABLED or owner != self.owner[joint]:",
           "        if self.state[joint] is not DriveState.ENABLED:",
           ("tests/test_can_simdrive.py",),
           "the drive takes a COMMAND from any owner token"),
    Mutant("drive_enables_without_watchdog", "drivers/can/simdrive.py",
           "        if state is not DriveState.DISABLED or owner == NO_OWNER or self.watchdog_ms[joint] == 0:",
           "        if state is not DriveState.DISABLED or owner == NO_OWNER:",
           ("tests/test_can_simdrive.py",),
           "the drive accepts ENABLE with its watchdog off"),
    Mutant("drive_estop_length_checked", "drivers/can/simdrive.py",
           "                dlc = -1 if command in ANY_LENGTH_COMMANDS else DLC[command]",
           "                dlc = DLC[command]",
           ("tests/test_can_simdrive.py",),
           "a per-node ESTOP with a data length other than 0 is dropped as malformed"),
    Mutant("drive_estop_keeps_old_code", "drivers/can/simdrive.py",
           "        if self.state[joint] is not DriveState.FAULT or (code is FaultCode.ESTOP\n"
           "                                                        and self.fault[joint] is not FaultCode.ESTOP):",
           "        if self.state[joint] is not DriveState.FAULT:",
           ("tests/test_can_simdrive.py",),
           "an ESTOP to a drive already in FAULT keeps the old fault code"),
    Mutant("drive_sync_out_of_sequence_ignored", "drivers/can/simdrive.py",
           "            if any(state is DriveState.ENABLED for state in self.state):",
           "            if False:",
           ("tests/test_can_simdrive.py",),
           "the drive resynchronizes on a SYNC out of sequence while ENABLED (a second SYNC source)"),
    Mutant("drive_set_watchdog_unbounded", "drivers/can/simdrive.py",
           "        elif not WATCHDOG_MIN_MS <= ms <= WATCHDOG_MAX_MS:",
           "        elif False:",
           ("tests/test_can_simdrive.py",),
           "the drive accepts any SET_WATCHDOG value (1 to 65,535 ms)"),
)


class PatchError(Exception):
    """A mutant's snippet does not match the code exactly once: the mutant is stale, not killed."""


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


def patched(mutant: Mutant, text: str) -> str:
    """``text`` with the mutant applied; :class:`PatchError` unless the snippet matches exactly once."""
    found = text.count(mutant.old)
    if found != 1:
        raise PatchError(f"patch does not apply: the snippet matches {found} times in {mutant.path} "
                         "(expected once; the code changed, update the mutant)")
    return text.replace(mutant.old, mutant.new)


def apply(mutant: Mutant, tree: Path) -> str:
    """Patch the copy; returns the patch as a unified diff.  :class:`PatchError` if it does not apply."""
    path = tree / mutant.path
    if not path.is_file():
        raise PatchError(f"patch does not apply: {mutant.path} does not exist")
    text = path.read_text(encoding="utf-8")
    new_text = patched(mutant, text)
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


@dataclasses.dataclass
class Result:
    mutant: Mutant
    status: str                    # "killed", "SURVIVED", "patch does not apply"
    failing: list[str]
    seconds: float
    diff: str = ""

    @property
    def killed(self) -> bool:
        return self.status == "killed"


def run_mutant(m: Mutant, tree: Path) -> Result:
    """Apply ``m`` to ``tree``, run its tests, restore the file (with its time stamp)."""
    target = tree / m.path
    original = tree.parent / f"original-{tree.name}"
    original.unlink(missing_ok=True)
    if target.is_file():
        shutil.copy2(target, original)
    t0 = time.perf_counter()
    try:
        diff = apply(m, tree)
        status, output = run(m.command(), tree)
    except PatchError as exc:
        return Result(m, "patch does not apply", [str(exc)], 0.0)
    finally:
        if original.is_file():
            shutil.copy2(original, target)              # restored, time stamp included
    seconds = time.perf_counter() - t0
    killed = status != 0
    fails = failing_tests(output)
    if killed and not fails:
        fails = [output.strip().splitlines()[-1] if output.strip() else f"exit {status}"]
    return Result(m, "killed" if killed else "SURVIVED", fails, seconds, diff)


def table(results: list[Result]) -> str:
    rows = ["| mutant | where | what it breaks | tests run | result | killed by (first failing) | time [s] |",
            "|---|---|---|---|---|---|---:|"]
    for r in results:
        m = r.mutant
        status = "killed" if r.killed else f"**{r.status}**"
        fails = "<br>".join(f"`{f}`" for f in r.failing[:2]) or "-"
        rows.append(f"| `{m.name}` | `{m.path}` | {m.what} | `{' '.join(m.tests)}` | {status} | {fails} | "
                    f"{r.seconds:.0f} |")
    killed = sum(r.killed for r in results)
    stale = [r.mutant.name for r in results if r.status == "patch does not apply"]
    survived = [r.mutant.name for r in results if r.status == "SURVIVED"]
    rows.append("")
    rows.append(f"{killed} of {len(results)} mutants killed"
                + (f"; survived: {', '.join(survived)}" if survived else "")
                + (f"; patch does not apply: {', '.join(stale)}" if stale else "") + ".")
    return "\n".join(rows)


DOCS = ROOT / "docs" / "testing.md"
BEGIN, END = "<!-- mutants table: begin (tools/mutants.py --docs) -->", "<!-- mutants table: end -->"


def write_docs(text: str, path: Path = DOCS) -> None:
    """Replace the block between the markers in docs/testing.md (appended if there is none)."""
    doc = path.read_text(encoding="utf-8")
    block = f"{BEGIN}\n{text}\n{END}"
    if BEGIN in doc and END in doc:
        doc = doc[:doc.index(BEGIN)] + block + doc[doc.index(END) + len(END):]
    else:
        doc = doc.rstrip("\n") + "\n\n" + block + "\n"
    tmp = path.with_suffix(".md.tmp")
    tmp.write_text(doc, encoding="utf-8")
    os.replace(tmp, path)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only", action="append", help="run only this mutant (repeatable)")
    ap.add_argument("--list", action="store_true", help="list the mutants and exit")
    ap.add_argument("--keep", action="store_true", help="keep the temporary trees")
    ap.add_argument("--no-baseline", action="store_true", help="skip the unmutated run")
    ap.add_argument("--jobs", type=int, default=1, help="mutants run at once, each on its own tree copy")
    ap.add_argument("--markdown", type=Path, help="also write the table to this file")
    ap.add_argument("--docs", action="store_true", help="write the table into docs/testing.md (between markers)")
    args = ap.parse_args(argv)
    mutants = [m for m in MUTANTS if not args.only or m.name in args.only]
    if args.list:
        for m in mutants:
            print(f"{m.name:36s} {m.path:28s} {m.what}")
        return 0
    work = Path(tempfile.mkdtemp(prefix="servostack-mutants-"))
    jobs = max(1, min(args.jobs, len(mutants)))
    trees = [work / f"tree{i}" for i in range(jobs)]
    for tree in trees:
        copy_tree(ROOT, tree)
    wall0 = time.perf_counter()
    if not args.no_baseline:
        targets = sorted({t for m in mutants for t in m.tests if t.startswith("tests/")})
        status, output = run([*PYTEST, *targets], trees[0])
        if status != 0:
            print(output[-3000:], file=sys.stderr)
            print(f"the unmutated tree fails its focused tests ({' '.join(targets)}): no table", file=sys.stderr)
            return 1
        print(f"unmutated tree: {' '.join(targets)} pass ({time.perf_counter() - wall0:.0f} s)",
              file=sys.stderr, flush=True)
    free: queue.Queue[Path] = queue.Queue()
    for tree in trees:
        free.put(tree)

    def one(m: Mutant) -> Result:
        tree = free.get()
        try:
            result = run_mutant(m, tree)
        finally:
            free.put(tree)
        print(f"{m.name}: {result.status} in {result.seconds:.0f} s ({', '.join(result.failing[:2]) or '-'})\n"
              f"{result.diff}", file=sys.stderr, flush=True)
        return result
    with concurrent.futures.ThreadPoolExecutor(jobs) as pool:      # each job is a subprocess
        results = list(pool.map(one, mutants))
    if not args.keep:
        shutil.rmtree(work, ignore_errors=True)
    text = table(results) + (f" Wall time {time.perf_counter() - wall0:.0f} s with {jobs} job(s) "
                             "(the machine was shared with other sessions).")
    print(text)
    if args.markdown:
        args.markdown.write_text(text + "\n", encoding="utf-8")
    if args.docs:
        write_docs(text)
    return 0 if all(r.killed for r in results) else 1


if __name__ == "__main__":
    sys.exit(main())
