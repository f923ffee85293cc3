"""Copies the final reports of the mixed test set (runs/final_227x227, runs/final_full: step 4
of docs/RESULTS.md "How these were made") into docs/figures and prints their sections
("## 227x227 ...", "## Full size") as Markdown, to paste over those sections of docs/RESULTS.md.
The rest of that page is written by hand.

    .venv/bin/python docs/results/assemble.py > /tmp/mixed.md
"""

import shutil
from pathlib import Path

sizes = ["227x227", "full"]
fig = Path("docs/figures")
tables = []
for size in sizes:
    src = Path(f"runs/final_{size}")
    dst = fig / f"mixed_{size}"
    if dst.exists():
        shutil.rmtree(dst)
    dst.mkdir(parents=True)
    for f in [
        "summary.md",
        "summary.json",
        "per_pair.csv",
        "pairs.json",
        "roe_curve.png",
        "roe_curve.svg",
        "rte_curve.png",
        "rte_curve.svg",
    ]:
        shutil.copy(src / f, dst / f)
    for f in src.glob("hybrid_rule*.json"):
        shutil.copy(f, dst / f.name)
    scenes = sorted(p.name for p in src.glob("scene_*"))
    for s in scenes:
        (dst / s).mkdir()
        for f in ["summary.md", "roe_curve.png", "roe_curve.svg", "rte_curve.png", "rte_curve.svg"]:
            shutil.copy(src / s / f, dst / s / f)
    part = [f"## {'227x227 (squashed, as the paper)' if size == '227x227' else 'Full size'}", ""]
    md = (src / "summary.md").read_text().split("\n### ")
    overall = md[0].strip()
    part += [overall.replace("### ", "### All test pairs: "), ""]
    part += [
        f"![ROE, all pairs at {size}](figures/mixed_{size}/roe_curve.png) ![RTE, all pairs at {size}](figures/mixed_{size}/rte_curve.png)",
        "",
    ]
    for s, block in zip(scenes, md[1:]):
        part += ["### " + block.strip(), ""]
        part += [
            f"![ROE {s}](figures/mixed_{size}/{s}/roe_curve.png) ![RTE {s}](figures/mixed_{size}/{s}/rte_curve.png)",
            "",
        ]
    part += [
        f"SVG versions, raw per-pair records (`per_pair.csv`, vectors flattened as docs/FORMATS.md) and the hybrids' fitted rules with every rule tried on validation (`hybrid_rule*.json`) are in `docs/figures/mixed_{size}/`.",
        "",
    ]
    tables.append("\n".join(part))
print("\n".join(tables))
