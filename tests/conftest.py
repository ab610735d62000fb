"""Shared test helpers: where the realistic CALVIN sample lives, the real simulator, and small factories.

Tests that need ../shared or calvin_env ask for them through the fixtures below, which `missing()` them: a skip
without them, except where they must run: with CI=true or OE_REQUIRE_SIM=1 (CI has both) a missing one fails the
test, and so does any skip of a test marked `sim` or `shared`. Tests are marked from the fixtures they use
(`shared`: ../shared, `sim`: calvin_env), and the run ends with the count of such skips (0 in CI).
"""

from __future__ import annotations

import importlib.util
import os
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SHARED = ROOT.parent / "shared"
SIM_MINI = SHARED / "calvin_sim_mini"
FIXTURE = ROOT / "fixtures" / "calvin_tiny"  # committed: what the ordinary tests stand on


def sim_required() -> bool:
    """CI (CI=true) and OE_REQUIRE_SIM=1: the real-simulator tests must run, never skip."""
    return os.environ.get("CI", "").lower() in ("true", "1") or os.environ.get("OE_REQUIRE_SIM") == "1"


MISSING = "missing prerequisite: "  # how a skip by missing() starts (counted at the end of the run)
# Fixtures that stand for a prerequisite CI has -> the marker a test using one (directly or not) gets.
PREREQUISITES = {"sim_mini": "shared", "shared_calvin": "shared", "calvin_env_installed": "sim"}


def missing(what: str) -> None:
    """Skip for a missing prerequisite, or fail where it must be present."""
    if sim_required():
        pytest.fail(f"{what} (required: CI=true / OE_REQUIRE_SIM=1)", pytrace=False)
    pytest.skip(MISSING + what)


def pytest_configure(config) -> None:
    for marker in set(PREREQUISITES.values()):  # also declared in pyproject.toml; here for any rootdir
        config.addinivalue_line("markers", f"{marker}: needs a prerequisite CI has (tests/conftest.py PREREQUISITES)")


def pytest_collection_modifyitems(items) -> None:
    for item in items:
        for fixture, marker in PREREQUISITES.items():
            if fixture in item.fixturenames and item.get_closest_marker(marker) is None:
                item.add_marker(marker)


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item, call):
    outcome = yield
    report = outcome.get_result()
    marked = [m for m in ("sim", "shared") if item.get_closest_marker(m) is not None]
    if report.skipped and sim_required() and (marked or MISSING in str(report.longrepr)):
        report.outcome = "failed"
        report.longrepr = f"a `{'/'.join(marked) or 'prerequisite'}` test may not skip in CI: {report.longrepr}"


def pytest_terminal_summary(terminalreporter) -> None:
    skipped = [r for r in terminalreporter.stats.get("skipped", []) if MISSING in str(r.longrepr)]
    terminalreporter.write_line(f"skipped for a missing ../shared or calvin_env: {len(skipped)}"
                                + (" (CI has both: CI=true or OE_REQUIRE_SIM=1 fails them)" if skipped else ""))


@pytest.fixture(scope="session")
def calvin_root() -> Path:
    """The CALVIN root the ordinary tests convert and read: the committed fixture."""
    return FIXTURE


@pytest.fixture(scope="session")
def sim_mini() -> Path:
    """The real-simulator CALVIN sample beside the repo; tests that need it skip when it is absent."""
    if not (SIM_MINI / "training").is_dir():
        missing("../shared/calvin_sim_mini is not present")
    return SIM_MINI


@pytest.fixture(scope="session")
def shared_calvin() -> Path:
    path = SHARED / "calvin"
    if not path.is_dir():
        missing("../shared/calvin is not present")
    return path


@pytest.fixture(scope="session")
def calvin_env_installed() -> None:
    """calvin_env imports (scripts/setup.sh installs it when its source is at hand)."""
    if importlib.util.find_spec("calvin_env") is None:
        missing("calvin_env is not installed (scripts/setup.sh --calvin-env PATH)")


@pytest.fixture(scope="session")
def sim_mini_shards(sim_mini, tmp_path_factory) -> Path:
    """sim_mini converted once per session with every window in every subset: a root with training/ + validation/."""
    from oe_data.config import SUBSETS, ConvertConfig
    from oe_data.convert import convert

    root = tmp_path_factory.mktemp("sim-mini-shards") / "shards"
    convert(sim_mini, root, ConvertConfig(fractions={s: 1.0 for s in SUBSETS}))
    return root


@pytest.fixture(scope="session")
def fixture_shards(tmp_path_factory) -> Path:
    """The committed fixture converted once per session with every window in every subset (training/ + validation/)."""
    from oe_data.config import SUBSETS, ConvertConfig
    from oe_data.convert import convert

    root = tmp_path_factory.mktemp("fixture-shards") / "shards"
    convert(FIXTURE, root, ConvertConfig(fractions={s: 1.0 for s in SUBSETS}))
    return root


@pytest.fixture(scope="session")
def tiny_detector_dirs(tmp_path_factory) -> dict[str, Path]:
    """name -> folder of every open-vocabulary detector's tiny random model (OWLv2, Grounding DINO; seed 0), saved
    once per session with save_pretrained, as a user's local model folders. Tests only read them."""
    import importlib

    from oe_data.detect.registry import DETECTORS, OPEN_VOCABULARY

    dirs = {}
    for name in OPEN_VOCABULARY:
        module = importlib.import_module(DETECTORS[name].split(":")[0])
        path = tmp_path_factory.mktemp(name)
        model, processor = module.tiny_parts(seed=0)
        model.save_pretrained(path)
        processor.save_pretrained(path)
        dirs[name] = path
    return dirs


@pytest.fixture(scope="module")
def one_torch_thread():
    """Tiny matrices: one torch thread is faster, immune to other jobs on a shared CPU and fixes the reduction order."""
    import torch

    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)
