"""Turn one pytest run of the vcan tier into the tier's verdict and exit status.

Usage: ``python verdict.py PYTEST_STATUS JUNIT_XML [--strict] [--tier NAME]`` (NAME: vcan, the
default, or comedi: the tier the line names).  Prints one line and exits with:
pytest's own status when tests ran; 78 when pytest collected nothing, or skipped every test
(or, with ``--strict``, skipped any test) -- a tier that tested nothing must never read as a pass.
"""
from __future__ import annotations

import sys
import xml.etree.ElementTree as ElementTree
from pathlib import Path

NOTHING_TESTED = 78


def counts(junit_path: Path) -> dict[str, int]:
    """Sum tests/skipped/failures/errors over the testsuite elements of a JUnit XML file."""
    root = ElementTree.parse(junit_path).getroot()
    suites = [root] if root.tag == "testsuite" else root.findall("testsuite")
    totals = {"tests": 0, "skipped": 0, "failures": 0, "errors": 0}
    for suite in suites:
        for key in totals:
            totals[key] += int(suite.get(key, 0))
    return totals


def verdict(pytest_status: int, junit_path: Path, strict: bool, tier: str = "vcan") -> tuple[int, str]:
    """Return (exit status, one-line message) for the tier."""
    if not junit_path.exists():
        if pytest_status == 0:
            return NOTHING_TESTED, f"{tier} tier: DID NOT RUN (pytest wrote no report)"
        return pytest_status, f"{tier} tier: FAILED (pytest exit status {pytest_status}, no report)"
    c = counts(junit_path)
    ran = c["tests"] - c["skipped"]
    tally = f"{ran} run, {c['skipped']} skipped, {c['failures']} failed, {c['errors']} errors"
    if pytest_status == 5 or c["tests"] == 0:
        return NOTHING_TESTED, f"{tier} tier: DID NOT RUN (pytest collected no {tier} tests)"
    if pytest_status == 0 and ran == 0:
        return NOTHING_TESTED, f"{tier} tier: DID NOT RUN (every test was skipped: {tally})"
    if pytest_status == 0 and strict and c["skipped"]:
        return NOTHING_TESTED, f"{tier} tier: FAILED under --strict (tests were skipped: {tally})"
    if pytest_status == 0:
        return 0, f"{tier} tier: PASSED ({tally})"
    return pytest_status, f"{tier} tier: FAILED (pytest exit status {pytest_status}: {tally})"


def main(argv: list[str]) -> int:
    rest = argv[2:]
    tier = rest[rest.index("--tier") + 1] if "--tier" in rest[:-1] else "vcan"
    status, message = verdict(int(argv[0]), Path(argv[1]), "--strict" in rest, tier)
    print(message, flush=True)
    return status


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
