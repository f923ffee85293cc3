"""The Python environment is the committed lock: `make test` (scripts/setup.sh dev) installs
requirements/dev.lock exactly, and pyproject.toml's ranges admit every locked version."""

import re
import sys
import sysconfig
from importlib import metadata
from pathlib import Path

import pytest
import tomllib
from packaging.requirements import Requirement
from packaging.utils import canonicalize_name

REPO = Path(__file__).resolve().parent.parent
LOCKS = REPO / "requirements"


def _pins(lock: Path) -> dict[str, str]:
    pins = {}
    for line in lock.read_text().splitlines():
        m = re.match(r"^([A-Za-z0-9][A-Za-z0-9._-]*)==([^ \\;]+)", line)
        if m:
            pins[canonicalize_name(m.group(1))] = m.group(2)
    return pins


def test_every_pin_has_hashes() -> None:
    for lock in ("dev.lock", "runtime.lock"):
        text = (LOCKS / lock).read_text()
        entries = re.split(r"\n(?=[A-Za-z0-9])", text.split("\n", 2)[2])
        for entry in entries:
            if entry.strip():
                assert "--hash=sha256:" in entry, f"{lock}: no hash for {entry.split()[0]}"


def test_the_runtime_lock_is_a_subset_of_the_dev_lock() -> None:
    dev, runtime = _pins(LOCKS / "dev.lock"), _pins(LOCKS / "runtime.lock")
    assert {"numpy", "onnxruntime", "maturin", "pip"} <= set(runtime)
    assert {k: dev.get(k) for k in runtime} == runtime


def test_pyproject_ranges_admit_the_locked_versions() -> None:
    project = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]
    reqs = list(project["dependencies"])
    for extra in project["optional-dependencies"].values():
        reqs += extra
    pins = _pins(LOCKS / "dev.lock")
    for text in reqs:
        req = Requirement(text)
        name = canonicalize_name(req.name)
        assert name in pins, f"{req.name} is required but not locked"
        assert req.specifier.contains(pins[name]), f"{req.name}=={pins[name]} outside {req}"


def test_the_environment_is_the_dev_lock_exactly() -> None:
    if Path(sys.prefix).resolve() != (REPO / ".venv").resolve():
        pytest.skip(f"not the project's .venv ({sys.prefix})")
    # the venv's site-packages only: sys.path may hold more (Ray puts its vendored psutil and
    # colorama there once imported), which pip did not install
    site = sorted({sysconfig.get_paths()["purelib"], sysconfig.get_paths()["platlib"]})
    installed = {
        canonicalize_name(d.metadata["Name"]): d.version for d in metadata.distributions(path=site)
    }
    installed.pop("relpose", None)
    assert installed == _pins(LOCKS / "dev.lock")
