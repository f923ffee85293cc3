"""Shared fixtures: the real test data and the CLI.

``data`` is the small real data copied into the repository (``tests/fixtures/data``: the DTU
calibration, the dino sparse ring, DTU scan 24 at 384x384), so the suite runs on a fresh clone.
``shared`` is the larger real data beside the repository (``../shared/data``, or where
``RELPOSE_SHARED_DATA`` says): tests that need it are skipped with a reason when it is absent.
"""

import os
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent
DATA = REPO / "tests" / "fixtures" / "data"
SHARED = Path(os.environ.get("RELPOSE_SHARED_DATA") or REPO.parent / "shared" / "data")
CLI = REPO / "target" / "release" / "relpose"

# Each pytest-xdist worker gets its own Ray folder (sockets, session logs), inherited by the
# CLI and `python -m relpose.distributed` it runs: two local Ray clusters sharing /tmp/ray
# (one per worker) reconfigure each other's session logs.
if "PYTEST_XDIST_WORKER" in os.environ:
    os.environ.setdefault("RAY_TMPDIR", f"/tmp/ray-relpose-{os.environ['PYTEST_XDIST_WORKER']}")


@pytest.fixture(scope="session")
def data() -> Path:
    """The small real data sets shipped in the repository."""
    assert DATA.is_dir(), f"the test fixtures are missing: expected {DATA}"
    return DATA


@pytest.fixture(scope="session")
def shared() -> Path:
    """The larger real data beside the repository; skips the test when it is absent."""
    if not SHARED.is_dir():
        pytest.skip(f"larger real data not found at {SHARED} (set RELPOSE_SHARED_DATA)")
    return SHARED


@pytest.fixture(scope="session")
def cli() -> Path:
    """The release CLI built by the README's setup."""
    assert CLI.is_file(), f"build the CLI first: cargo build --release ({CLI} is missing)"
    return CLI
