"""docs/API.md is what scripts/api_reference.py makes of the stub and the module's docstrings."""

import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent


def test_the_api_reference_is_the_stub() -> None:
    made = subprocess.run(
        [sys.executable, str(REPO / "scripts" / "api_reference.py")],
        check=True,
        capture_output=True,
        text=True,
        timeout=120,
    ).stdout
    written = (REPO / "docs" / "API.md").read_text()
    assert made == written, (
        "docs/API.md is not the current stub: .venv/bin/python scripts/api_reference.py > docs/API.md"
    )
    for name in (
        "class `Estimator`",
        "PoseEstimate.draw(",
        "PoseEstimate.matches:",
        "## Functions",
    ):
        assert name in made, name
