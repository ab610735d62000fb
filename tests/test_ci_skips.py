"""tests/conftest.py's rule, run in an inner pytest without ../shared: a test that needs ../shared or calvin_env
(or is marked sim/shared) skips locally and fails in CI (OE_REQUIRE_SIM=1); other skips stay skips; the run ends
with the count of prerequisite skips."""

from __future__ import annotations

import pytest

from tests.conftest import ROOT

pytest_plugins = ["pytester"]

INNER = '''
import pytest

def test_reads_shared(sim_mini):
    assert sim_mini.is_dir()

def test_indirectly(sim_mini_shards):
    assert sim_mini_shards

@pytest.mark.sim
def test_marked_sim_skipping():
    pytest.skip("no renderer here")

def test_unrelated_skip():
    pytest.skip("tesseract is not installed")

def test_plain():
    assert True
'''


@pytest.fixture
def inner(pytester, monkeypatch):
    monkeypatch.delenv("CI", raising=False)
    monkeypatch.delenv("OE_REQUIRE_SIM", raising=False)
    pytester.makeconftest((ROOT / "tests" / "conftest.py").read_text())  # its ../shared does not exist there
    pytester.makepyfile(test_inner=INNER)
    return pytester


def test_without_ci_prerequisite_skips_are_skips_and_counted(inner):
    result = inner.runpytest("-p", "no:cacheprovider", "-rs")
    result.assert_outcomes(passed=1, skipped=4)
    result.stdout.fnmatch_lines(["skipped for a missing ../shared or calvin_env: 2 (CI has both*",
                                 "*missing prerequisite: ../shared/calvin_sim_mini is not present*"])


def test_in_ci_every_prerequisite_skip_fails(inner, monkeypatch):
    monkeypatch.setenv("OE_REQUIRE_SIM", "1")
    result = inner.runpytest("-p", "no:cacheprovider")
    outcomes = result.parseoutcomes()
    assert outcomes.get("passed") == 1 and outcomes.get("skipped") == 1  # only the unrelated skip
    assert outcomes.get("failed", 0) + outcomes.get("errors", outcomes.get("error", 0)) == 3
    result.stdout.fnmatch_lines(["*required: CI=true / OE_REQUIRE_SIM=1*", "*a `sim` test may not skip in CI*",
                                 "skipped for a missing ../shared or calvin_env: 0"])
