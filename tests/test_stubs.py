"""The type stubs of the compiled module match it (mypy.stubtest) and type-check."""

import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent


def test_stubtest_agrees_with_the_compiled_module():
    out = subprocess.run(
        [sys.executable, "-m", "mypy.stubtest", "relpose._relpose"],
        capture_output=True,
        text=True,
        cwd=REPO,
        check=False,
    )
    assert out.returncode == 0, out.stdout + out.stderr
