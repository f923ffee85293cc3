"""A pool of cached trunk features, so a frozen pretrained trunk runs once per rendered pair.

With ``--cache-blocks K`` the first K stages of the branch are frozen; each new pair is rendered,
preprocessed and pushed through those stages once, its features (float16) go into a pool that
keeps the most recent ``capacity`` pairs, and the optimiser steps on minibatches drawn from the
pool (``--reuse`` steps per new batch). Features are also written to ``cache/`` in the run
folder in shards, so a resumed run starts with its pool refilled.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import torch

from relpose.train.data import PairBatch
from relpose.train.models import SiamesePoseNet


class _Trunk(torch.nn.Module):
    def __init__(self, model: SiamesePoseNet, stop: int) -> None:
        super().__init__()
        self.encoder = model.encoder
        self.stop = stop

    def forward(self, image: torch.Tensor) -> torch.Tensor:
        return self.encoder.trunk(image, self.stop)


class OnnxTrunk:
    """The frozen trunk run by onnxruntime (several times faster than PyTorch on CPU for the
    depthwise convolutions of EfficientNet), checked against PyTorch when built."""

    def __init__(
        self,
        model: SiamesePoseNet,
        stop: int,
        path: Path,
        threads: int = 2,
        check: torch.Tensor | None = None,
        tolerance: float = 1e-3,
    ) -> None:
        import warnings

        import onnxruntime as ort

        cfg = model.config
        wrapper = _Trunk(model, stop).eval()
        was = model.training
        model.eval()
        example = torch.zeros(1, 3, cfg.input_height, cfg.input_width)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            torch.onnx.export(
                wrapper,
                (example,),
                str(path),
                input_names=["image"],
                output_names=["features"],
                dynamic_axes={"image": {0: "batch"}, "features": {0: "batch"}},
                opset_version=17,
                dynamo=False,
            )
        model.train(was)
        opts = ort.SessionOptions()
        opts.intra_op_num_threads = threads
        opts.log_severity_level = 3
        self.session = ort.InferenceSession(str(path), opts, providers=["CPUExecutionProvider"])
        if check is not None:
            with torch.no_grad():
                model.eval()
                ref = wrapper(check.float()).numpy()
                model.train(was)
            got = self(check)
            diff = (
                float(np.abs(got.float().numpy() - ref).max())
                if got.dtype == torch.float16
                else float(np.abs(got.numpy() - ref).max())
            )
            scale = float(np.abs(ref).max())
            if diff > tolerance * max(scale, 1.0):
                raise AssertionError(
                    f"onnxruntime trunk differs from PyTorch by {diff} (scale {scale})"
                )

    def __call__(self, images: torch.Tensor) -> torch.Tensor:
        out = self.session.run(None, {"image": np.ascontiguousarray(images.float().numpy())})[0]
        return torch.from_numpy(out)


class FeaturePool:
    """Most recent ``capacity`` pairs as trunk features after ``stop`` branch stages."""

    def __init__(
        self,
        model: SiamesePoseNet,
        stop: int,
        capacity: int,
        directory: Path | None,
        shard_pairs: int = 256,
        runtime: OnnxTrunk | None = None,
    ) -> None:
        self.model = model
        self.runtime = runtime
        self.stop = stop
        self.capacity = capacity
        self.directory = directory
        self.shard_pairs = shard_pairs
        self.size = 0
        self._next = 0
        self._fa: torch.Tensor | None = None
        self._fb: torch.Tensor | None = None
        self._q = torch.zeros(capacity, 4)
        self._t = torch.zeros(capacity, 3)
        self._tex = torch.zeros(capacity, dtype=torch.bool)
        self._pending: list[dict[str, np.ndarray]] = []
        if directory is not None:
            directory.mkdir(parents=True, exist_ok=True)

    @torch.no_grad()
    def features(self, images: torch.Tensor, batch: int = 32) -> torch.Tensor:
        """Trunk features of preprocessed images (float16)."""
        if self.runtime is not None:
            return torch.cat(
                [self.runtime(images[i : i + batch]).half() for i in range(0, len(images), batch)]
            )
        was = self.model.training
        self.model.eval()
        out = [
            self.model.encoder.trunk(images[i : i + batch].float(), self.stop).half()
            for i in range(0, len(images), batch)
        ]
        self.model.train(was)
        return torch.cat(out)

    def to_features(self, batch: PairBatch) -> PairBatch:
        """The same pairs with images replaced by trunk features."""
        return PairBatch(
            self.features(batch.image_a),
            self.features(batch.image_b),
            batch.q,
            batch.t,
            batch.textured,
            batch.source,
        )

    def _put(
        self,
        fa: torch.Tensor,
        fb: torch.Tensor,
        q: torch.Tensor,
        t: torch.Tensor,
        tex: torch.Tensor,
    ) -> None:
        if self._fa is None:
            self._fa = torch.zeros(self.capacity, *fa.shape[1:], dtype=torch.float16)
            self._fb = torch.zeros(self.capacity, *fb.shape[1:], dtype=torch.float16)
        assert self._fb is not None
        for i in range(len(q)):
            j = self._next
            self._fa[j], self._fb[j], self._q[j], self._t[j], self._tex[j] = (
                fa[i],
                fb[i],
                q[i],
                t[i],
                tex[i],
            )
            self._next = (j + 1) % self.capacity
            self.size = min(self.size + 1, self.capacity)

    def add(self, batch: PairBatch) -> None:
        """Encode a batch of new pairs and add them (the oldest drop out when full)."""
        f = self.to_features(batch)
        self._put(f.image_a, f.image_b, f.q, f.t, f.textured)
        if self.directory is not None:
            self._pending.append(
                {
                    "fa": f.image_a.numpy(),
                    "fb": f.image_b.numpy(),
                    "q": f.q.numpy(),
                    "t": f.t.numpy(),
                    "textured": f.textured.numpy(),
                }
            )
            if sum(len(p["q"]) for p in self._pending) >= self.shard_pairs:
                self.flush()

    def flush(self) -> None:
        """Write pending features to a new shard."""
        if self.directory is None or not self._pending:
            return
        arrays = {k: np.concatenate([p[k] for p in self._pending]) for k in self._pending[0]}
        shards = self._shards()
        index = int(shards[-1].stem.split("_")[1]) + 1 if shards else 0
        path = self.directory / f"shard_{index:06d}.npz"
        tmp = path.with_name(path.stem + ".tmp.npz")
        np.savez(tmp, **arrays)  # type: ignore[arg-type]
        os.replace(tmp, path)
        self._pending = []
        self._prune()

    def _shards(self) -> list[Path]:
        """Shard files, oldest first."""
        if self.directory is None:
            return []
        return sorted(
            p for p in self.directory.glob("shard_*.npz") if not p.name.endswith(".tmp.npz")
        )

    def _newest(self) -> tuple[list[Path], int]:
        """The newest shards that together hold ``capacity`` pairs (all of them when fewer),
        oldest first, and how many pairs they hold: what a resumed run refills from."""
        chosen: list[Path] = []
        total = 0
        for path in reversed(self._shards()):
            if total >= self.capacity:
                break
            with np.load(path) as z:
                total += len(z["q"])
            chosen.insert(0, path)
        return chosen, total

    def _prune(self) -> None:
        """Delete the shards older than :meth:`_newest`'s, so the cache folder does not grow
        forever."""
        kept = set(self._newest()[0])
        for old in self._shards():
            if old not in kept:
                old.unlink(missing_ok=True)

    def load(self) -> int:
        """Refill from the shards on disk (newest ``capacity`` pairs); returns the pairs loaded."""
        chosen, total = self._newest()
        for path in chosen:
            with np.load(path) as z:
                self._put(
                    torch.from_numpy(z["fa"]),
                    torch.from_numpy(z["fb"]),
                    torch.from_numpy(z["q"]),
                    torch.from_numpy(z["t"]),
                    torch.from_numpy(z["textured"]),
                )
        return min(total, self.capacity)

    def sample(self, n: int, rng: np.random.Generator) -> PairBatch:
        """``n`` pairs drawn uniformly from the pool (as float32 features)."""
        if self.size == 0 or self._fa is None or self._fb is None:
            raise RuntimeError("the feature pool is empty")
        idx = torch.from_numpy(rng.integers(0, self.size, size=n))
        return PairBatch(
            self._fa[idx].float(),
            self._fb[idx].float(),
            self._q[idx],
            self._t[idx],
            self._tex[idx],
            [],
        )
