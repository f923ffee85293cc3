"""The documentation's code blocks, run: every fenced block of README.md and docs/GUIDE.md, and
the sh/python blocks of docs/FORMATS.md, docs/INFERENCE.md and docs/SYNTH.md, so that the
examples cannot rot.

sh blocks run with ``bash -euo pipefail``, ``relpose`` on PATH being target/release/relpose;
python blocks with the .venv's Python. Each block runs in a fresh temporary folder laid out as
the checkout (``data/``, ``tests/fixtures``, ``models/``, ``benches``, ``.venv`` linked in), with
the guide's placeholders made real: ``a.jpg``/``b.jpg`` are the bundled DTU pair as JPEG with an
EXIF focal length, ``photos/`` three Strecha views, ``project/`` a COLMAP project. A block that
cannot run here says so in its fence (```` ```sh no-test ````); those are few and listed.
"""

from __future__ import annotations

import filecmp
import json
import math
import os
import re
import shutil
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent
RELPOSE = REPO / "target" / "release" / "relpose"
VENV_PYTHON = REPO / ".venv" / "bin" / "python"
PYTHON = VENV_PYTHON if VENV_PYTHON.exists() else Path(sys.executable)
FIXTURES = REPO / "tests" / "fixtures" / "data"

EVERY_BLOCK = ("README.md", "docs/GUIDE.md")  # each block runs or is marked no-test
RUNNABLE_BLOCKS = ("docs/FORMATS.md", "docs/INFERENCE.md", "docs/SYNTH.md")  # sh/python ones
LANGUAGES = {"sh": "bash", "bash": "bash", "python": "python"}
NO_TEST = "no-test"
MAX_NO_TEST = 5
# Why a block may be marked no-test: something in it that this test cannot have.
NO_TEST_REASONS = {
    "make demo": "make rebuilds the environment and the binary",
    "maturin build": "builds the wheel (a release build of everything)",
    "ray start": "a Ray cluster on other nodes",
    "--minutes 60": "an hour of training",
}
TIMEOUT_S = 180

FENCE = re.compile(r"^ {0,3}(?P<fence>`{3,}|~{3,})(?P<info>[^`]*)$")


@dataclass(frozen=True)
class Block:
    doc: str
    line: int  # of the opening fence, 1-based
    lang: str
    flags: tuple[str, ...]
    code: str

    @property
    def id(self) -> str:
        return f"{self.doc}:{self.line}"

    @property
    def runs(self) -> bool:
        return self.lang in LANGUAGES and NO_TEST not in self.flags


def read_blocks(doc: str) -> list[Block]:
    """The fenced code blocks of a Markdown file (CommonMark fences, no nesting)."""
    blocks: list[Block] = []
    lines = (REPO / doc).read_text(encoding="utf-8").splitlines()
    i = 0
    while i < len(lines):
        m = FENCE.match(lines[i])
        if not m:
            i += 1
            continue
        fence, words = m["fence"], m["info"].split()
        start, i = i, i + 1
        while i < len(lines):
            close = lines[i].strip()
            if close.startswith(fence[0] * len(fence)) and not close.strip(fence[0]):
                break
            i += 1
        else:
            raise AssertionError(f"{doc}:{start + 1}: code block not closed")
        lang = words[0] if words else ""
        blocks.append(
            Block(doc, start + 1, lang, tuple(words[1:]), "\n".join(lines[start + 1 : i]) + "\n")
        )
        i += 1
    return blocks


def documented_blocks() -> list[Block]:
    return [b for doc in EVERY_BLOCK + RUNNABLE_BLOCKS for b in read_blocks(doc)]


def runnable_blocks() -> list[Block]:
    return [b for b in documented_blocks() if b.runs]


# What a block must print or write beyond exiting with 0, keyed by a line of the block.
@dataclass(frozen=True)
class Expect:
    doc: str
    line_in_block: str
    output: tuple[str, ...] = ()
    files: tuple[str, ...] = ()


EXPECTATIONS = (
    Expect(
        "README.md",
        "relpose eval --pairs pairs.json --out-dir eval",
        ("intrinsics given", '"method": "two-stage:default"', "1 pair (1 with ground truth)"),
        ("pairs.json", "estimates.csv", "eval/summary.json", "eval/roe.png", "matches.png"),
    ),
    Expect("README.md", "est.estimate_batch", ("matches",), ("matches.png",)),
    Expect("docs/GUIDE.md", "--draw matches.png --json", ('"k_a"',), ("matches.png",)),
    Expect(
        "docs/GUIDE.md",
        "relpose infer a.jpg b.jpg --json",
        ("intrinsics exif",),
        ("estimate.json",),
    ),
    Expect(
        "docs/GUIDE.md", "--intrinsics-file intrinsics.csv", ("intrinsics given", "intrinsics file")
    ),
    Expect(
        "docs/GUIDE.md",
        "relpose export-colmap --estimates",
        ("co-visibility overlap >= 0.3", "3 two-view geometries (3 with F)"),
        ("two_view_geometries.txt",),
    ),
    Expect(
        "docs/GUIDE.md",
        "--out database.db",
        ("3 images (3 with known intrinsics), 3 pairs with matches", "num_reg_frames = 3"),
        ("database.db", "sparse/0/cameras.bin"),
    ),
    Expect(
        "docs/GUIDE.md",
        "--retrieval 10",
        ("3 images, 3 candidate pairs", "3 pairs in"),
        ("estimates.csv",),
    ),
    Expect(
        "docs/GUIDE.md",
        "--out pairs.txt",
        ("3 images, 3 candidate pairs", "the hloc list names images relative to", "3 pairs over"),
        ("pairs.txt", "estimates.json"),
    ),
    Expect(
        "docs/GUIDE.md",
        "--compare-method cnn",
        ("3 pairs (3 with ground truth)", "cnn:default", "scan24: 49 views", "scan1: 49 views"),
        ("eval/summary.json", "eval/estimates-cnn.json", "demo.json", "colmap.json"),
    ),
    Expect(
        "docs/GUIDE.md",
        "--rig --positions 64",
        (
            "64 views, 1107 pairs with frustum overlap >= 0.5",
            "16 views, 120 pairs with frustum overlap >= 0",
        ),
        ("rig64.json", "dino.csv"),
    ),
    Expect("docs/GUIDE.md", "relpose.distributed --help", ("--address", "--actors")),
    Expect("docs/GUIDE.md", "relpose.train --help", ("--real-holdout-every", "--init-model")),
    Expect("docs/GUIDE.md", "est.estimate_pairs(pairs)", ("pair_list", "'under_10'")),
    Expect(
        "docs/GUIDE.md", "geometry.estimate_relative_pose", ("RelativePose(", "(4, 227, 227, 3)")
    ),
    Expect(
        "docs/INFERENCE.md",
        "benches/quantize.py",
        ("default-int8",),
        ("models/default-int8/encoder.onnx",),
    ),
    Expect("docs/SYNTH.md", "relpose synth --out data/demo_scan", ("wrote 49 views",)),
)


def expectations_for(block: Block) -> list[Expect]:
    return [e for e in EXPECTATIONS if e.doc == block.doc and e.line_in_block in block.code]


@pytest.fixture(scope="module")
def placeholders(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """a.jpg and b.jpg: the bundled pair as JPEGs whose EXIF gives the focal length."""
    from PIL import Image

    out = tmp_path_factory.mktemp("placeholders")
    for src, name in (("dtu_scan24_000.png", "a.jpg"), ("dtu_scan24_010.png", "b.jpg")):
        exif = Image.Exif()
        # FocalLengthIn35mmFilm: fx 925.5 px over the 543-pixel diagonal of 384x384 -> 74 mm
        exif.get_ifd(0x8769)[0xA405] = 74
        Image.open(REPO / "data" / "example" / src).convert("RGB").save(
            out / name, quality=95, exif=exif
        )
    return out


def workspace(root: Path, block: Block, placeholders: Path) -> dict[str, str]:
    """Lays out ``root`` as the checkout for ``block``; the environment to run it in."""
    links = {
        "data/example": REPO / "data" / "example",
        "data/demo_scan": REPO / "data" / "demo_scan",
        "tests/fixtures": REPO / "tests" / "fixtures",
        "models/default": REPO / "models" / "default",
        "models/xfeat": REPO / "models" / "xfeat",
        "benches": REPO / "benches",
        ".venv": REPO / ".venv",
        "project": FIXTURES / "colmap_strecha",
        "a.jpg": placeholders / "a.jpg",
        "b.jpg": placeholders / "b.jpg",
        "bin/relpose": RELPOSE,
    }
    if "--out data/demo_scan" in block.code:  # the block writes it anew
        del links["data/demo_scan"]
    for name, target in links.items():
        (root / name).parent.mkdir(parents=True, exist_ok=True)
        (root / name).symlink_to(target)
    (root / "photos").mkdir()
    for image in sorted((FIXTURES / "strecha_mini" / "images").glob("*.jpg")):
        shutil.copy(image, root / "photos" / image.name)
    env = dict(os.environ)
    env["PATH"] = f"{root / 'bin'}{os.pathsep}{PYTHON.parent}{os.pathsep}{env.get('PATH', '')}"
    env["PYTHONDONTWRITEBYTECODE"] = "1"
    return env


def snapshot(*trees: Path) -> dict[str, tuple[int, int]]:
    return {
        str(p): (p.stat().st_size, p.stat().st_mtime_ns)
        for tree in trees
        for p in tree.rglob("*")
        if p.is_file()
    }


def test_blocks_are_runnable_or_marked() -> None:
    """Every block of the README and the guide runs here, or its fence says no-test for a reason
    this test names; there are few such blocks."""
    marked = []
    for doc in EVERY_BLOCK:
        blocks = read_blocks(doc)
        assert sum(b.runs for b in blocks) >= (2 if doc == "README.md" else 8), (
            f"{doc}: too few blocks found"
        )
        for b in blocks:
            assert b.lang in LANGUAGES, (
                f"{b.id}: a block needs a language of {sorted(LANGUAGES)}, not {b.lang!r}"
            )
            if NO_TEST in b.flags:
                marked.append(b)
    for doc in RUNNABLE_BLOCKS:
        marked += [b for b in read_blocks(doc) if NO_TEST in b.flags]
    for b in marked:
        reasons = [why for key, why in NO_TEST_REASONS.items() if key in b.code]
        assert reasons, f"{b.id}: marked {NO_TEST} without a reason this test knows:\n{b.code}"
        print(f"{b.id} ({NO_TEST}: {'; '.join(reasons)}):\n{b.code}")
    assert 0 < len(marked) <= MAX_NO_TEST, [b.id for b in marked]


def test_readme_starts_with_the_two_make_targets() -> None:
    lines = (REPO / "README.md").read_text(encoding="utf-8").splitlines()
    assert lines[0] == "# relpose"
    body = [line for line in lines[1:] if line.strip()]
    assert body[0].split()[:2] == ["```sh", NO_TEST]
    assert body[1].startswith("make demo   # ") and body[2].startswith("make test   # ")
    assert body[3] == "```"
    # one line of each command's measured time on a fresh clone, with the machine and the date
    assert re.fullmatch(
        r"Measured from a fresh clone on .+ \(.+, \d{4}-\d\d-\d\d\): `make demo` \d+ min \d+ s, "
        r"`make test` \d+ min \d+ s .*",
        body[4],
    ), body[4]


def test_every_expectation_names_one_runnable_block() -> None:
    blocks = runnable_blocks()
    for e in EXPECTATIONS:
        found = [b.id for b in blocks if e in expectations_for(b)]
        assert len(found) == 1, f"{e.doc}: {e.line_in_block!r} is in blocks {found}"


@pytest.mark.parametrize("block", runnable_blocks(), ids=lambda b: b.id)
def test_block_runs(block: Block, tmp_path: Path, placeholders: Path) -> None:
    guarded = (REPO / "data", REPO / "models", REPO / "tests" / "fixtures")
    before = snapshot(*guarded)
    env = workspace(tmp_path, block, placeholders)
    if LANGUAGES[block.lang] == "bash":
        command = ["bash", "-euo", "pipefail", "-c", block.code]
    else:
        (tmp_path / "block.py").write_text(block.code, encoding="utf-8")
        command = [str(PYTHON), "block.py"]
    run = subprocess.run(
        command,
        check=False,
        cwd=tmp_path,
        env=env,
        capture_output=True,
        text=True,
        timeout=TIMEOUT_S,
    )
    output = run.stdout + run.stderr
    assert run.returncode == 0, (
        f"{block.id} exited with {run.returncode}:\n{block.code}\n--- output:\n{output}"
    )
    for e in expectations_for(block):
        for text in e.output:
            assert text in output, f"{block.id}: {text!r} not in the output:\n{output}"
        for name in e.files:
            assert (tmp_path / name).is_file(), f"{block.id}: {name} not written"
    if "--out data/demo_scan" in block.code:  # the committed demo scan is what the block makes
        cmp = filecmp.dircmp(tmp_path / "data" / "demo_scan", REPO / "data" / "demo_scan")
        assert_same_tree(cmp)
    assert snapshot(*guarded) == before, f"{block.id} changed files of the checkout"


def assert_same_tree(cmp: filecmp.dircmp[str]) -> None:
    assert not (cmp.left_only or cmp.right_only), (cmp.left, cmp.left_only, cmp.right_only)
    _, mismatch, errors = filecmp.cmpfiles(cmp.left, cmp.right, cmp.common_files, shallow=False)
    assert not (mismatch or errors), (cmp.left, mismatch, errors)
    for sub in cmp.subdirs.values():
        assert_same_tree(sub)


def test_formats_intrinsics_csv_is_read_by_relpose(tmp_path: Path) -> None:
    """The CSV example of docs/FORMATS.md ("Intrinsics file") is the K of two Strecha views that
    relpose reads: a row by path with K for the original 1536x1024 (rescaled to the stored
    384x256) and a row by bare file name; the pose it gives is the ground truth's."""
    csv = [b for b in read_blocks("docs/FORMATS.md") if b.lang == "csv"]
    assert len(csv) == 1
    (tmp_path / "intrinsics.csv").write_text(csv[0].code, encoding="utf-8")
    shutil.copytree(FIXTURES / "strecha_mini" / "images", tmp_path / "images")

    def relpose(*args: str) -> str:
        run = subprocess.run(
            [str(RELPOSE), *args],
            check=False,
            cwd=tmp_path,
            capture_output=True,
            text=True,
            timeout=TIMEOUT_S,
        )
        assert run.returncode == 0, run.stdout + run.stderr
        return run.stdout

    record = json.loads(
        relpose(
            "infer",
            "images/0000.jpg",
            "images/0001.jpg",
            "--json",
            "--intrinsics-file",
            "intrinsics.csv",
        )
    )
    assert record["intrinsics"] == "file", record
    truth = json.loads(relpose("pairs", str(FIXTURES / "strecha_mini"), "--min-overlap", "0"))
    gt = next(p for p in truth if (p["id_a"], p["id_b"]) == ("0000", "0001"))
    cos = abs(sum(x * y for x, y in zip(record["q"], gt["q"])))
    assert 2 * math.degrees(math.acos(min(cos, 1.0))) < 1.0, (record["q"], gt["q"])


LINK = re.compile(r"\[[^\]]*\]\((?P<target>[^)\s]+)\)")


def slug(heading: str) -> str:
    """GitHub's anchor of a Markdown heading."""
    text = re.sub(r"[^\w\- ]", "", heading.strip().lower())
    return text.replace(" ", "-")


def test_links_of_the_readme_and_the_guide_resolve() -> None:
    """Every relative link names a file of the repository, and its #anchor a heading there."""
    checked = 0
    for doc in EVERY_BLOCK:
        text = (REPO / doc).read_text(encoding="utf-8")
        for m in LINK.finditer(text):
            target = m["target"]
            if re.match(r"[a-z]+://", target):
                continue
            path, _, anchor = target.partition("#")
            file = (REPO / doc).parent / path if path else REPO / doc
            assert file.exists(), f"{doc}: link to {target}: no such file"
            if anchor:
                headings = re.findall(r"^#+ (.*)$", file.read_text(encoding="utf-8"), re.M)
                assert anchor in {slug(h) for h in headings}, (
                    f"{doc}: link to {target}: no such heading"
                )
            checked += 1
    assert checked >= 15, checked
