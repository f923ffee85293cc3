"""Training and validation data: synthetic pairs from the core's renderer, real scenes from the
core's dataset readers, both preprocessed by the core (``relpose._relpose.prepare_image``) so
that training and inference see exactly the same pixels.
"""

from __future__ import annotations

import queue
import threading
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from relpose import _relpose


@dataclass(frozen=True)
class InputSpec:
    """How an image becomes network input (mirrors the model metadata in docs/FORMATS.md)."""

    width: int
    height: int
    resize: str = "squash"
    shorter: int | None = None
    mean: tuple[float, float, float] = (0.485, 0.456, 0.406)
    std: tuple[float, float, float] = (0.229, 0.224, 0.225)

    def prepare(
        self,
        image: np.ndarray,
        resize: str | None = None,
        crop_offset: tuple[int, int] | None = None,
    ) -> np.ndarray:
        """One HxWx3 uint8 image -> float32 (3, H, W), through the Rust core."""
        mode = resize or self.resize
        shorter = self.shorter if mode == "shorter-crop" else None
        if mode == "shorter-crop" and shorter is None:
            shorter = min(self.width, self.height)
        out = _relpose.prepare_image(
            np.ascontiguousarray(image),
            self.width,
            self.height,
            resize=mode,
            shorter=shorter,
            mean=list(self.mean),
            std=list(self.std),
            crop_offset=crop_offset,
        )
        return np.asarray(out, dtype=np.float32)


@dataclass(frozen=True)
class SynthSource:
    """One kind of synthetic pair: a scene family and a camera rig, with a sampling weight."""

    family: str
    rig: str
    weight: float = 1.0

    @property
    def name(self) -> str:
        """``family:rig``."""
        return f"{self.family}:{self.rig}"


# The synthetic mix (docs/SYNTH.md has each family's translation directions): object
# scenes on the DTU rig, the ring and random caps; free motion around a point; forward and
# backward motion (driving, walking); hand-held turns on the spot.
DEFAULT_SOURCES = (
    SynthSource("object", "dtu49", 0.3),
    SynthSource("object", "ring", 0.15),
    SynthSource("object", "cap", 0.1),
    SynthSource("free", "random", 0.15),
    SynthSource("forward", "random", 0.2),
    SynthSource("handheld", "random", 0.1),
)


def parse_sources(text: str) -> tuple[SynthSource, ...]:
    """``object:dtu49:0.5,free:random:0.25`` -> sources (weight optional, default 1)."""
    out = []
    for item in text.split(","):
        parts = item.strip().split(":")
        if len(parts) not in (2, 3):
            raise ValueError(f"source {item!r} is not family:rig[:weight]")
        out.append(SynthSource(parts[0], parts[1], float(parts[2]) if len(parts) == 3 else 1.0))
    if not out or sum(s.weight for s in out) <= 0:
        raise ValueError(f"no source with a positive weight in {text!r}")
    return tuple(out)


def textures_dir() -> str:
    """scikit-image's bundled sample photographs (textures of the synthetic scenes)."""
    import skimage.data

    return str(Path(skimage.data.__file__).parent)


@dataclass
class PairBatch:
    """A batch of preprocessed pairs with ground truth (q with w >= 0, unit t)."""

    image_a: torch.Tensor
    image_b: torch.Tensor
    q: torch.Tensor
    t: torch.Tensor
    textured: torch.Tensor
    source: list[str] = field(default_factory=list)

    def __len__(self) -> int:
        return int(self.q.shape[0])


def render_synth(
    source: SynthSource,
    seed: int,
    start: int,
    count: int,
    render_size: tuple[int, int],
    textureless_share: float,
    supersample: int = 1,
    photo_effects: bool = False,
    specular: bool = False,
) -> dict[str, np.ndarray]:
    """``count`` rendered pairs of ``source`` (indices ``start..start+count`` of ``seed``);
    ``photo_effects``: vignetting, blur and JPEG per view (the core's ``synth::photo``);
    ``specular``: highlights on 60 % of the surfaces (the core's ``synth::world::Gloss``)."""
    return dict(
        _relpose.synth_pairs(
            seed,
            start,
            count,
            render_size[0],
            render_size[1],
            family=source.family,
            rig=source.rig,
            textureless_share=textureless_share,
            textures_dir=textures_dir(),
            supersample=supersample,
            photo_effects=photo_effects,
            specular=specular,
        )
    )


def to_batch(
    raw: Sequence[tuple[Any, dict[str, np.ndarray]]],
    spec: InputSpec,
    rng: np.random.Generator | None = None,
    augment: bool = False,
) -> PairBatch:
    """Preprocess rendered pairs into a batch. With ``augment``, half of the pairs are resized by
    ``shorter-crop`` with a random crop offset instead of ``squash`` (both images alike)."""
    ims_a, ims_b, qs, ts, tex, names = [], [], [], [], [], []
    for source, d in raw:
        for i in range(len(d["q"])):
            a, b = d["image_a"][i], d["image_b"][i]
            mode, off = None, None
            if augment and rng is not None and rng.random() < 0.5:
                mode = "shorter-crop"
                off = _random_crop_offset(a.shape, spec, rng)
            ims_a.append(spec.prepare(a, mode, off))
            ims_b.append(spec.prepare(b, mode, off))
            qs.append(d["q"][i])
            ts.append(d["t"][i])
            tex.append(bool(d["textured"][i]) if "textured" in d else True)
            names.append(source.name)
    return PairBatch(
        image_a=torch.from_numpy(np.stack(ims_a)),
        image_b=torch.from_numpy(np.stack(ims_b)),
        q=torch.from_numpy(np.stack(qs).astype(np.float32)),
        t=torch.from_numpy(np.stack(ts).astype(np.float32)),
        textured=torch.tensor(tex),
        source=names,
    )


def _random_crop_offset(
    shape: tuple[int, ...], spec: InputSpec, rng: np.random.Generator
) -> tuple[int, int]:
    """A crop offset (x, y) inside the shorter-side-resized image."""
    h, w = shape[0], shape[1]
    shorter = spec.shorter or min(spec.width, spec.height)
    scale = shorter / min(h, w)
    rw, rh = round(w * scale), round(h * scale)
    return int(rng.integers(0, max(rw - spec.width, 0) + 1)), int(
        rng.integers(0, max(rh - spec.height, 0) + 1)
    )


class RealPairs:
    """Frustum-overlap pairs of real scenes the core's readers load, images held in memory.

    A source of training pairs beside the synthetic ones (``--real DIR``); draws are random
    (seeded by the stream): a scene uniformly, then one of its pairs, each pair in both
    orders equally often. With ``holdout_every`` K,
    pairs that touch a held-out view (:func:`relpose.datasets.held_out_view`) are left out, and
    so are pairs without a baseline (two views with one camera centre have no translation
    direction to learn: the core leaves them out of ``scene.pairs`` with a warning that counts
    them), so one such pair no longer stops a whole scene.
    """

    def __init__(
        self,
        dirs: Sequence[str | Path],
        min_overlap: float = 0.5,
        weight: float = 0.2,
        holdout_every: int = 0,
    ) -> None:
        from relpose import datasets

        self.weight = weight
        self.pairs: list[dict[str, Any]] = []
        self.images: dict[str, np.ndarray] = {}
        self.names: list[str] = []
        # Pair indices per scene: draws pick a scene first, so that a scene of 55 pairs
        # (fountain) is trained on as often as one of 3,600 (the dino hemisphere).
        self.by_scene: list[np.ndarray] = []
        for d in dirs:
            scene = datasets.load(Path(d))
            first = len(self.pairs)
            for p in datasets.view_split(
                scene.pairs(min_overlap=min_overlap), holdout_every, held_out=False
            ):
                for key in ("image_a", "image_b"):
                    if p[key] not in self.images:
                        self.images[p[key]] = np.asarray(_relpose.load_image(p[key]))
                self.pairs.append(dict(p))
            if len(self.pairs) > first:
                self.names.append(scene.name)
                self.by_scene.append(np.arange(first, len(self.pairs)))
        if not self.pairs:
            raise ValueError(f"no pairs with overlap >= {min_overlap} in {list(dirs)}")

    @property
    def name(self) -> str:
        """``real:<scene>+<scene>``."""
        return "real:" + "+".join(self.names)

    def draw(self, count: int, rng: np.random.Generator) -> dict[str, Any]:
        """``count`` random pairs as a dict like :func:`render_synth`'s, but with the images
        as lists of HxWx3 arrays (the scenes' own sizes)."""
        ims_a, ims_b, qs, ts = [], [], [], []
        scenes = rng.integers(0, len(self.by_scene), size=count)
        for i in (self.by_scene[k][rng.integers(0, len(self.by_scene[k]))] for k in scenes):
            p = self.pairs[int(i)]
            a, b = self.images[p["image_a"]], self.images[p["image_b"]]
            q, t = np.asarray(p["q"], dtype=np.float64), np.asarray(p["t"], dtype=np.float64)
            if rng.random() < 0.5:  # the reversed pair, inverted by the core
                a, b = b, a
                inv = _relpose.RelativePose(list(map(float, q)), list(map(float, t))).inverse()
                q, t = np.asarray(inv.q), np.asarray(inv.t)
            ims_a.append(a)
            ims_b.append(b)
            qs.append(q)
            ts.append(t)
        # Images stay a list: scenes differ in size (to_batch resizes each to the input).
        return {
            "image_a": ims_a,
            "image_b": ims_b,
            "q": np.stack(qs),
            "t": np.stack(ts),
            "textured": np.ones(count, dtype=bool),
        }


@dataclass
class StreamState:
    """Where the synthetic stream is: next pair index per source (saved in checkpoints)."""

    next_index: dict[str, int] = field(default_factory=dict)
    draws: int = 0


class SynthStream:
    """An endless, resumable stream of training batches rendered on the fly.

    Each batch is made of chunks of ``chunk`` consecutive pairs of one source, the source drawn
    by weight. Pair indices only grow, so no pair repeats and a resumed run continues where it
    stopped. A background thread renders and preprocesses ahead of the training loop.
    """

    def __init__(
        self,
        sources: Sequence[SynthSource],
        spec: InputSpec,
        batch_size: int,
        seed: int,
        render_size: tuple[int, int],
        textureless_share: float = 0.3,
        chunk: int = 4,
        augment: bool = True,
        state: StreamState | None = None,
        prefetch: int = 3,
        real: RealPairs | None = None,
        supersample: int = 1,
        photo_effects: bool = False,
        specular: bool = False,
    ) -> None:
        self.real = real
        self.supersample = supersample
        self.photo_effects = photo_effects
        self.specular = specular
        self.sources = tuple(sources)
        self.spec = spec
        self.batch_size = batch_size
        self.seed = seed
        self.render_size = render_size
        self.textureless_share = textureless_share
        self.chunk = max(1, min(chunk, batch_size))
        self.augment = augment
        self.state = state or StreamState()
        for s in self.sources:
            self.state.next_index.setdefault(s.name, 0)
        self._queue: queue.Queue[tuple[PairBatch, StreamState] | BaseException] = queue.Queue(
            maxsize=prefetch
        )
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.consumed = StreamState(dict(self.state.next_index), self.state.draws)

    def _make(self, state: StreamState) -> PairBatch:
        weights = np.array([s.weight for s in self.sources], dtype=np.float64)
        weights /= weights.sum()
        rng = np.random.default_rng([self.seed, 7919, state.draws])
        state.draws += 1
        raw: list[tuple[Any, dict[str, np.ndarray]]] = []
        remaining = self.batch_size
        while remaining > 0:
            n = min(self.chunk, remaining)
            if self.real is not None and rng.random() < self.real.weight:
                raw.append((self.real, self.real.draw(n, rng)))
                remaining -= n
                continue
            source = self.sources[int(rng.choice(len(self.sources), p=weights))]
            start = state.next_index[source.name]
            raw.append(
                (
                    source,
                    render_synth(
                        source,
                        self.seed,
                        start,
                        n,
                        self.render_size,
                        self.textureless_share,
                        self.supersample,
                        self.photo_effects,
                        self.specular,
                    ),
                )
            )
            state.next_index[source.name] = start + n
            remaining -= n
        return to_batch(raw, self.spec, rng, self.augment)

    def _worker(self) -> None:
        state = StreamState(dict(self.state.next_index), self.state.draws)
        try:
            while not self._stop.is_set():
                batch = self._make(state)
                snapshot = StreamState(dict(state.next_index), state.draws)
                while not self._stop.is_set():
                    try:
                        self._queue.put((batch, snapshot), timeout=0.5)
                        break
                    except queue.Full:
                        continue
        except BaseException as e:  # handed to the consumer, which re-raises it
            self._queue.put(e)

    def __iter__(self) -> Iterator[PairBatch]:
        if self._thread is None:
            self._thread = threading.Thread(target=self._worker, daemon=True)
            self._thread.start()
        while True:
            item = self._queue.get()
            if isinstance(item, BaseException):
                raise item
            batch, snapshot = item
            self.consumed = snapshot
            yield batch

    def close(self) -> None:
        """Stop the background thread."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=30)


def validation_set(
    sources: Sequence[SynthSource],
    spec: InputSpec,
    pairs_per_source: int,
    seed: int,
    render_size: tuple[int, int],
    textureless_share: float = 0.3,
    supersample: int = 1,
) -> PairBatch:
    """Held-out synthetic pairs: another seed than training's, so other scenes; no augmentation."""
    raw = [
        (s, render_synth(s, seed, 0, pairs_per_source, render_size, textureless_share, supersample))
        for s in sources
    ]
    return to_batch(raw, spec)


def iter_batches(batch: PairBatch, size: int) -> Iterator[PairBatch]:
    """Consecutive slices of ``batch`` of at most ``size`` pairs."""
    for i in range(0, len(batch), size):
        sl = slice(i, i + size)
        yield PairBatch(
            batch.image_a[sl],
            batch.image_b[sl],
            batch.q[sl],
            batch.t[sl],
            batch.textured[sl],
            batch.source[sl],
        )


def mean_translation_direction(
    raw: dict[str, Any] | None = None, t: np.ndarray | None = None
) -> np.ndarray:
    """Unit mean of translation directions (the image-blind baseline's translation)."""
    arr = np.asarray(t if t is not None else raw["t"] if raw is not None else [], dtype=np.float64)
    m = arr.mean(axis=0)
    n = np.linalg.norm(m)
    if not np.isfinite(n) or n == 0:
        raise ValueError("mean translation direction undefined (no pairs or they cancel out)")
    return m / n
