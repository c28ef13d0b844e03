"""Property: whatever document or bytes ``servostack check`` is given, it ends with exit 0 or 2 -
never an internal error, a traceback or a hang (a watchdog bounds each case).

Four sources of input: random YAML documents built from the schema's own keys, random bytes, the
shipped paper config with random byte edits, and random ``--set`` overrides.
"""
from __future__ import annotations

import signal
import string
from pathlib import Path

import pytest
import yaml
from hypothesis import HealthCheck, given, settings, strategies as st

from stack.cli import main
from stack.config import Mapping, Tagged
from stack.schema import TOP
from tests.conftest import CONFIGS

PAPER = CONFIGS / "paper_simulation.yaml"
PAPER_TEXT = PAPER.read_bytes()
CASE_BOUND_S = 60          # a hang detector, not a speed test: a case takes milliseconds


def _paths(spec, prefix: str = "") -> list[str]:
    out = []
    fields = spec.fields if isinstance(spec, Mapping) else {}
    if isinstance(spec, Tagged):
        fields = {"kind": None}
        for variant in spec.variants.values():
            fields.update(variant.fields)
    for key, sub in fields.items():
        path = f"{prefix}.{key}" if prefix else key
        out.append(path)
        if sub is not None:
            out += _paths(sub, path)
    return out


KEYS = _paths(TOP)
WORDS = sorted({part for k in KEYS for part in k.split(".")}) + ["extends", "kind", "<<"]


class Hang(BaseException):
    """Raised by the watchdog; a BaseException, so the CLI's own handlers cannot swallow it."""


def check(capsys, *argv: str) -> None:
    def alarm(_signum, _frame):
        raise Hang(f"check did not finish within {CASE_BOUND_S} s: {argv!r}")

    previous = signal.signal(signal.SIGALRM, alarm)
    signal.setitimer(signal.ITIMER_REAL, CASE_BOUND_S)
    try:
        status = main(["check", *argv])
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, previous)
    cap = capsys.readouterr()
    assert status in (0, 2), cap.err
    assert "Traceback" not in cap.err
    if status == 2:
        assert 1 <= len(cap.err.strip().splitlines()) <= 3, cap.err


scalars = st.one_of(st.none(), st.booleans(), st.integers(-10 ** 40, 10 ** 40),
                    st.floats(allow_nan=True, allow_infinity=True), st.text(max_size=20),
                    st.sampled_from(["1e-3", "0x1f", "0o17", "yes", "~", "sine", "lsq", "sim", "can", "../x"]))
values = st.recursive(scalars, lambda inner: st.one_of(
    st.lists(inner, max_size=5),
    st.dictionaries(st.sampled_from(WORDS) | st.text(max_size=8), inner, max_size=5)), max_leaves=30)
documents = st.dictionaries(st.sampled_from(WORDS), values, max_size=6)

SETTINGS = settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture,
                                                                            HealthCheck.too_slow])


@SETTINGS
@given(doc=documents, extend=st.booleans())
def test_random_yaml_documents(capsys, tmp_path: Path, doc, extend):
    if extend:
        doc = {"extends": str(PAPER), **{k: v for k, v in doc.items() if k != "extends"}}
    path = tmp_path / "random.yaml"
    path.write_text(yaml.safe_dump(doc, allow_unicode=True))
    check(capsys, str(path))


@SETTINGS
@given(data=st.binary(max_size=3000))
def test_random_bytes(capsys, tmp_path: Path, data):
    path = tmp_path / "random.yaml"
    path.write_bytes(data)
    check(capsys, str(path))


@SETTINGS
@given(edits=st.lists(st.tuples(st.integers(0, len(PAPER_TEXT)), st.integers(0, 8), st.binary(max_size=6)),
                      min_size=1, max_size=4))
def test_shipped_config_with_random_edits(capsys, tmp_path: Path, edits):
    data = bytearray(PAPER_TEXT.replace(b"extends: adeptone_xl.yaml", f"extends: {CONFIGS / 'adeptone_xl.yaml'}".encode()))
    for at, cut, insert in edits:
        data[at:at + cut] = insert
    path = tmp_path / "edited.yaml"
    path.write_bytes(bytes(data))
    check(capsys, str(path))


@SETTINGS
@given(key=st.sampled_from(KEYS) | st.text(string.ascii_lowercase + "._[]", max_size=20),
       value=st.text(max_size=30) | st.sampled_from(["1e-3", "[1, 2]", "{a: 1}", "&a [*a]", "1" * 50, "-1", ".nan"]))
def test_random_overrides(capsys, key, value):
    check(capsys, str(PAPER), "--set", f"{key}={value}")


def test_the_watchdog_fires_on_a_hang(capsys, monkeypatch):
    """The time bound is real: a check that hangs is reported, not waited for."""
    import stack.cli
    import time
    monkeypatch.setitem(globals(), "CASE_BOUND_S", 0.2)
    monkeypatch.setitem(stack.cli.COMMANDS, "check", lambda args: time.sleep(30) or 0)
    with pytest.raises(Hang):
        check(capsys, str(PAPER))


@pytest.mark.slow
@settings(max_examples=400, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture,
                                                                  HealthCheck.too_slow])
@given(doc=documents, data=st.binary(max_size=3000))
def test_many_random_documents_and_bytes(capsys, tmp_path: Path, doc, data):
    path = tmp_path / "random.yaml"
    path.write_text(yaml.safe_dump({"extends": str(PAPER), **doc}, allow_unicode=True))
    check(capsys, str(path))
    path.write_bytes(data)
    check(capsys, str(path))
