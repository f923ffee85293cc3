"""Shared fixtures: paths to the real data beside the repository and to the CLI."""

from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent
SHARED = REPO.parent / "shared" / "data"
CLI = REPO / "target" / "release" / "relpose"


@pytest.fixture(scope="session")
def shared() -> Path:
    """The real DTU / Middlebury data (``../shared/data``)."""
    assert SHARED.is_dir(), f"the real test data is missing: expected {SHARED}"
    return SHARED


@pytest.fixture(scope="session")
def cli() -> Path:
    """The release CLI built by the README's setup."""
    assert CLI.is_file(), f"build the CLI first: cargo build --release ({CLI} is missing)"
    return CLI
