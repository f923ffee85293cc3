"""The wheel as a user installs it (README, "Install the wheel"): `maturin build` makes one
wheel that, pip-installed into a fresh venv, gives the `relpose` command, `python -m relpose`
and `import relpose`, with the package's version and the bundled model."""

import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent
PAIR = [REPO / "data" / "example" / f"dtu_scan24_{i:03}.png" for i in (0, 10)]


def _run(*args: object, **kw: object) -> subprocess.CompletedProcess[str]:
    return subprocess.run([str(a) for a in args], check=False, capture_output=True, text=True, **kw)  # type: ignore[call-overload]


@pytest.fixture(scope="module")
def wheel(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("wheel")
    maturin = Path(sys.executable).parent / "maturin"
    built = _run(maturin, "build", "--release", "--locked", "-q", "-o", out, cwd=REPO)
    assert built.returncode == 0, built.stderr[-2000:]
    (whl,) = out.glob("relpose-*.whl")
    return whl


def test_the_wheel_holds_the_command_and_the_licenses(wheel: Path) -> None:
    import relpose

    names = zipfile.ZipFile(wheel).namelist()
    assert wheel.name.startswith(f"relpose-{relpose.__version__}-")
    assert "relpose/__main__.py" in names
    assert any(n.endswith("/licenses/LICENSE-MIT") for n in names)
    assert any(n.endswith("/licenses/LICENSE-APACHE") for n in names)
    (ep,) = [n for n in names if n.endswith(".dist-info/entry_points.txt")]
    assert "relpose=relpose.__main__:main" in zipfile.ZipFile(wheel).read(ep).decode()


def test_a_fresh_venv_gets_the_command_and_the_module(wheel: Path, tmp_path: Path) -> None:
    venv = tmp_path / "venv"
    assert _run(sys.executable, "-m", "venv", venv).returncode == 0
    py, cmd = venv / "bin" / "python", venv / "bin" / "relpose"
    pip = [py, "-m", "pip", "install", "-q", "--disable-pip-version-check"]
    deps = _run(*pip, "--require-hashes", "--no-deps", "-r", REPO / "requirements" / "runtime.lock")
    assert deps.returncode == 0, deps.stderr[-2000:]
    inst = _run(*pip, "--no-deps", wheel)
    assert inst.returncode == 0, inst.stderr[-2000:]

    import relpose

    elsewhere = {"cwd": tmp_path}  # not the checkout: nothing found through the working dir
    version = _run(cmd, "--version", **elsewhere)
    assert version.returncode == 0 and version.stdout.strip() == f"relpose {relpose.__version__}"
    assert _run(py, "-m", "relpose", "--version", **elsewhere).stdout == version.stdout
    infer = _run(cmd, "infer", *PAIR, "--json", **elsewhere)
    assert infer.returncode == 0, infer.stderr
    import json

    rec = json.loads(infer.stdout)
    binary = _run(REPO / "target" / "release" / "relpose", "infer", *PAIR, "--json")
    assert rec == json.loads(binary.stdout) | {"time_ms": rec["time_ms"]}
    usage = _run(cmd, "infer", "--no-such-flag", **elsewhere)
    assert usage.returncode == 2 and "--no-such-flag" in usage.stderr
    mod = _run(py, "-c", "import relpose, sys; print(relpose.__file__)", **elsewhere)
    assert str(venv) in mod.stdout
