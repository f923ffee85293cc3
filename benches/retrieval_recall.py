"""Recall of true overlapping pairs by retrieval (``relpose pairs --retrieval K``) against
random pairs at the same K, on the real sets of ../shared/data.

    .venv/bin/python benches/retrieval_recall.py                    # every set, K = 5 and 10
    .venv/bin/python benches/retrieval_recall.py --sets dtu24 --k 5

For each set the truth is its pairs with frustum overlap >= ``--min-overlap`` (the core's
``scene.pairs``, the ground truth of ``relpose pairs``); retrieval is
``relpose.retrieval.retrieval_pairs`` on the views' images with the embedded default model
(each image's K most similar others, each unordered pair once); random draws as many distinct
pairs as retrieval found, uniformly among all pairs (mean of ``--trials`` seeds), and the
oracle takes each image's K others of highest true overlap (about the most any K-per-image list
can recall). Prints a Markdown table:
candidate pairs, recall (true pairs found over true pairs), precision (true pairs among the
candidates) and the seconds retrieval took (encoding included).

``--pooling`` adds, per set and K, the recall of other descriptors made from the same
embeddings (``Estimator.embed``) with the same exact top-K in numpy: ``flat`` (the core's
descriptor, as a check), ``mean`` and ``gem`` (p = 3) pooling over the feature map's positions
(its channel count from the model's ``relpose.train_config``), each L2-normalised.
"""

from __future__ import annotations

import argparse
import json
import os
import random
import sys
import time
from pathlib import Path

import numpy as np

from relpose import Estimator, _relpose
from relpose.retrieval import retrieval_pairs

SHARED = Path(
    os.environ.get("RELPOSE_SHARED_DATA", Path(__file__).resolve().parents[2] / "shared" / "data")
)

# name -> (dataset path under shared/data, near, far): depth ranges where the set has none
# (Middlebury dino: the gantry's 0.4-0.8 m, as docs/RESULTS.md uses).
SETS: dict[str, tuple[str, float | None, float | None]] = {
    "dtu24": ("dtu_scan24_384/scan24_par.txt", None, None),
    "dino": ("middlebury_dino/dino_par.txt", 0.4, 0.8),
    "dino_ring": ("dino_sparse_ring/dinoSR_par.txt", 0.4, 0.8),
    "fountain": ("strecha/fountain-P11", None, None),
    "castle": ("strecha/castle-P30", None, None),
}


def _key(a: int, b: int) -> tuple[int, int]:
    return (min(a, b), max(a, b))


def _pooled_candidates(emb: np.ndarray, channels: int, k: int) -> dict[str, set[tuple[int, int]]]:
    """Candidate pairs by exact top-k on flat, mean- and GeM-pooled descriptors."""
    n = emb.shape[0]
    fmap = emb.reshape(n, channels, -1)
    descs = {
        "flat": emb.reshape(n, -1),
        "mean": fmap.mean(axis=2),
        "gem": (np.clip(fmap, 1e-6, None) ** 3).mean(axis=2) ** (1 / 3),
    }
    out = {}
    for name, d in descs.items():
        d = d / np.linalg.norm(d, axis=1, keepdims=True)
        sim = d @ d.T
        np.fill_diagonal(sim, -np.inf)
        out[name] = {
            _key(i, int(j)) for i in range(n) for j in np.argsort(-sim[i], kind="stable")[:k]
        }
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--sets", default=",".join(SETS))
    ap.add_argument("--k", default="5,10")
    ap.add_argument("--min-overlap", type=float, default=0.5)
    ap.add_argument("--trials", type=int, default=20)
    ap.add_argument("--pooling", action="store_true", help="also flat / mean / GeM in numpy")
    args = ap.parse_args()
    est = Estimator(method="cnn")
    channels = int(json.loads(est.info["metadata"]["relpose.train_config"])["reduce"])
    print(
        "| set | views | true pairs | K | candidates | recall | precision "
        "| random recall | random precision | oracle recall | retrieval s |"
    )
    print("| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |")
    for name in args.sets.split(","):
        rel, near, far = SETS[name]
        path = SHARED / rel
        if not path.exists():
            print(f"skipping {name}: {path} not found", file=sys.stderr)
            continue
        scene = _relpose.load(path)
        n = len(scene)
        truth_pairs = scene.pairs(min_overlap=args.min_overlap, near=near, far=far)
        truth = {_key(p["index_a"], p["index_b"]) for p in truth_pairs}
        overlap = {
            _key(p["index_a"], p["index_b"]): p["overlap"]
            for p in scene.pairs(min_overlap=0.0, near=near, far=far)
        }
        images = [v.image for v in scene.views]
        emb = np.stack([est.embed(im).reshape(-1) for im in images]) if args.pooling else None
        for k in [int(x) for x in args.k.split(",")]:
            t0 = time.perf_counter()
            found = retrieval_pairs(images, k, est, scene=name)
            seconds = time.perf_counter() - t0
            got = {_key(p["index_a"], p["index_b"]) for p in found}
            hits = len(got & truth)
            # Random: as many distinct pairs as retrieval found, uniformly among all pairs.
            everything = [_key(i, j) for i in range(n) for j in range(i + 1, n)]
            rnd_recall = rnd_precision = 0.0
            for seed in range(args.trials):
                picks = set(random.Random(seed).sample(everything, len(got)))
                rnd_recall += len(picks & truth) / max(len(truth), 1) / args.trials
                rnd_precision += len(picks & truth) / len(picks) / args.trials
            oracle = {
                _key(i, j)
                for i in range(n)
                for j in sorted(
                    (j for j in range(n) if j != i),
                    key=lambda j, i=i: -overlap.get(_key(i, j), 0.0),
                )[:k]
            }
            print(
                f"| {name} | {n} | {len(truth)} | {k} | {len(got)} | "
                f"{hits / max(len(truth), 1):.2f} | {hits / len(got):.2f} | "
                f"{rnd_recall:.2f} | {rnd_precision:.2f} | "
                f"{len(oracle & truth) / max(len(truth), 1):.2f} | {seconds:.1f} |",
                flush=True,
            )
            if emb is not None:
                for pool, cand in _pooled_candidates(emb, channels, k).items():
                    rec = len(cand & truth) / max(len(truth), 1)
                    print(
                        f"|   {name} pooling {pool} | | | {k} | {len(cand)} | {rec:.2f} | | | | | |"
                    )


if __name__ == "__main__":
    main()
