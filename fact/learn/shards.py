"""On-disk feature shards, the torch Dataset over them, its collate function and the split by scene.

Shard format ``fact-shards/1``: one folder per dataset,

    ROOT/meta.json         {"format": "fact-shards/1", "task": "pcr" | "synthetic", "feature_names": [...],
                            "n_points": 2048, "n_features": 8, "config_hash": "<16 hex of the feature settings>",
                            "class_bounds_m": [0.03, 0.1, 0.25, 0.5], "n_classes": 5 | 10, "extra": {...}}
    ROOT/shard_00000.npz   plain numpy arrays (no pickles), n samples each:
                             coords    (n, N, 3) float32  points in the aligned frame (the target's sensor frame)
                             features  (n, N, F) float32  columns in meta.feature_names order
                             eps       (n,)      float64  point transformation error in metres (NaN allowed: synthetic)
                             label     (n,)      int64    class index (5 PCR classes or 10 synthetic levels)
                             scene_id  (n,)      str      scene the pair comes from (the unit of the split)
                             sensor    (n,)      str      sensor model name
                             pair      (n, 2)    int64    (target, source) scan indices
                             source    (n,)      str      'odometry' | 'perturbed' | 'synthetic'
                             key       (n,)      str      unique item key (what done.txt lists)
    ROOT/done.txt          keys of finished items, one per line: those in written shards, and items the
                           builder skipped (``ShardWriter.skip``); a restarted build skips them all.

Each shard is written to ``*.tmp`` and moved into place with ``os.replace``, then its keys are appended to
done.txt (flushed and fsynced), so a killed builder loses at most the shard it was filling. On reopening,
stale temp files are removed and keys of shards missing from done.txt (a kill between the two steps) are
added back, so no item is written twice.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import zlib
from collections.abc import Collection, Mapping, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np
import torch
from torch.utils.data import Dataset

from fact.errors import FactError
from fact.geometry import CLASS_BOUNDS_M, N_CLASSES, SYNTHETIC_LEVELS

FORMAT = "fact-shards/1"
TASK_CLASSES = {"pcr": N_CLASSES, "synthetic": len(SYNTHETIC_LEVELS)}
SOURCES = ("odometry", "perturbed", "synthetic")
STR_FIELDS = ("scene_id", "sensor", "source", "key")


def config_hash(settings: dict) -> str:
    """Short stable hash of feature-extraction settings (canonical JSON, sha256, 16 hex digits)."""
    text = json.dumps(settings, sort_keys=True, separators=(",", ":"), default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


@dataclass(frozen=True)
class ShardMeta:
    """What every shard of a dataset folder shares (meta.json)."""

    task: Literal["pcr", "synthetic"]
    feature_names: tuple[str, ...]
    n_points: int
    config_hash: str
    class_bounds_m: tuple[float, ...] = CLASS_BOUNDS_M
    extra: dict = field(default_factory=dict, compare=False)

    def __post_init__(self):
        if self.task not in TASK_CLASSES:
            raise FactError(f"unknown task {self.task!r}; expected one of {sorted(TASK_CLASSES)}")
        object.__setattr__(self, "feature_names", tuple(self.feature_names))
        object.__setattr__(self, "class_bounds_m", tuple(float(b) for b in self.class_bounds_m))

    @property
    def n_classes(self) -> int:
        """5 for the PCR task, 10 for the synthetic one."""
        return TASK_CLASSES[self.task]

    def to_json(self) -> dict:
        """The meta.json content."""
        d = asdict(self)
        d.update(format=FORMAT, n_features=len(self.feature_names), n_classes=self.n_classes)
        d["feature_names"], d["class_bounds_m"] = list(self.feature_names), list(self.class_bounds_m)
        return d


def read_meta(root: str | Path) -> ShardMeta:
    """Read and check ROOT/meta.json."""
    path = Path(root) / "meta.json"
    if not path.exists():
        raise FactError("not a feature-shard folder (no meta.json)", path.parent)
    try:
        d = json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise FactError(f"unreadable meta.json: {exc}", path) from None
    if d.get("format") != FORMAT:
        raise FactError(f"format {d.get('format')!r} is not {FORMAT!r}", path)
    try:
        keys = ("task", "feature_names", "n_points", "config_hash", "class_bounds_m")
        meta = ShardMeta(**{k: d[k] for k in keys}, extra=d.get("extra", {}))
    except KeyError as exc:
        raise FactError(f"meta.json lacks {exc}", path) from None
    if meta.class_bounds_m != CLASS_BOUNDS_M:
        raise FactError(f"class bounds {meta.class_bounds_m} differ from this version's {CLASS_BOUNDS_M}", path)
    return meta


def shard_files(root: str | Path) -> list[Path]:
    """The finished shard files of a folder, in order."""
    return sorted(Path(root).glob("shard_[0-9][0-9][0-9][0-9][0-9].npz"))


def load_shard(path: str | Path) -> dict[str, np.ndarray]:
    """All arrays of one shard file."""
    with np.load(path, allow_pickle=False) as z:
        return {k: z[k] for k in z.files}


def _atomic_write(path: Path, write) -> None:
    """Call write(file) on a temp file next to path, fsync, then move it into place."""
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "wb") as f:
        write(f)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


def _read_done(path: Path) -> list[str]:
    """Keys of done.txt; a last line cut short by a kill (no newline) is dropped from the file too."""
    if not path.exists():
        return []
    data = path.read_bytes()
    end = data.rfind(b"\n") + 1
    if end < len(data):
        os.truncate(path, end)
    return [k for k in data[:end].decode().split("\n") if k]


@dataclass
class Sample:
    """One registered pair's network input and labels, as the dataset builder produces it."""

    key: str
    coords: np.ndarray
    features: np.ndarray
    eps: float
    label: int
    scene_id: str
    sensor: str
    pair: tuple[int, int]
    source: Literal["odometry", "perturbed", "synthetic"]


class ShardWriter:
    """Appends samples to a shard folder, shard_size per file; resumable after a kill."""

    def __init__(self, root: str | Path, meta: ShardMeta, shard_size: int = 256):
        self.root, self.meta, self.shard_size = Path(root), meta, shard_size
        self.root.mkdir(parents=True, exist_ok=True)
        if (self.root / "meta.json").exists():
            old = read_meta(self.root)
            if old != meta:
                raise FactError(f"existing shards were built with other settings ({old} vs {meta})", self.root)
        else:
            _atomic_write(self.root / "meta.json", lambda f: f.write(json.dumps(meta.to_json(), indent=2).encode()))
        for tmp in self.root.glob("*.tmp"):
            tmp.unlink()
        self._done_path = self.root / "done.txt"
        self._done = set(_read_done(self._done_path))
        self._done_file = open(self._done_path, "a")
        shards = shard_files(self.root)
        for path in shards:  # a kill between os.replace and the done.txt append leaves keys unlisted
            with np.load(path, allow_pickle=False) as z:
                self._mark([str(k) for k in z["key"] if str(k) not in self._done])
        self._next = int(shards[-1].stem.split("_")[1]) + 1 if shards else 0
        self._pending: list[Sample] = []

    def __contains__(self, key: str) -> bool:
        return key in self._done or any(s.key == key for s in self._pending)

    @property
    def n_done(self) -> int:
        """Number of keys recorded as finished (written or skipped)."""
        return len(self._done)

    def _mark(self, keys: Sequence[str]) -> None:
        if not keys:
            return
        self._done_file.write("".join(k + "\n" for k in keys))
        self._done_file.flush()
        os.fsync(self._done_file.fileno())
        self._done.update(keys)

    def _check(self, s: Sample) -> None:
        m = self.meta
        if "\n" in s.key or not s.key:
            raise ValueError(f"bad sample key {s.key!r}")
        if s.coords.shape != (m.n_points, 3) or s.features.shape != (m.n_points, len(m.feature_names)):
            raise ValueError(f"sample {s.key}: coords {s.coords.shape} / features {s.features.shape} do not fit {m}")
        if not 0 <= s.label < m.n_classes or s.source not in SOURCES:
            raise ValueError(f"sample {s.key}: label {s.label} or source {s.source!r} invalid for task {m.task}")

    def append(self, sample: Sample) -> bool:
        """Queue a sample; writes a shard when shard_size are queued. False if its key is already done."""
        if sample.key in self:
            return False
        self._check(sample)
        self._pending.append(sample)
        if len(self._pending) >= self.shard_size:
            self.flush()
        return True

    def skip(self, key: str) -> None:
        """Record an item that yields no sample (e.g. too little overlap) so a restart skips it too."""
        if key not in self:
            self._mark([key])

    def flush(self) -> None:
        """Write the queued samples as one shard file (atomically), then list their keys in done.txt."""
        if not self._pending:
            return
        ps = self._pending
        arrays = {
            "coords": np.stack([s.coords for s in ps]).astype(np.float32),
            "features": np.stack([s.features for s in ps]).astype(np.float32),
            "eps": np.array([s.eps for s in ps], dtype=np.float64),
            "label": np.array([s.label for s in ps], dtype=np.int64),
            "pair": np.array([s.pair for s in ps], dtype=np.int64).reshape(len(ps), 2),
            **{name: np.array([str(getattr(s, name)) for s in ps], dtype=str) for name in STR_FIELDS},
        }
        _atomic_write(self.root / f"shard_{self._next:05d}.npz", lambda f: np.savez(f, **arrays))
        self._next += 1
        self._pending = []
        self._mark([str(k) for k in arrays["key"]])

    def close(self) -> None:
        """Flush what is queued and close done.txt."""
        self.flush()
        self._done_file.close()

    def __enter__(self) -> ShardWriter:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _rotation_z(angle: float) -> torch.Tensor:
    c, s = math.cos(angle), math.sin(angle)
    return torch.tensor([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


class FeatureDataset(Dataset):
    """The samples of one or more shard folders (held in memory), optionally only some scenes.

    ``drop_sources`` leaves out items by folder and source, e.g. {folder: ["odometry"]}: registrations
    on weakly constrained scans whose slides the features cannot see.

    ``n_points`` subsamples each sample's points (the ``small`` config uses 1024 of 2048): with ``augment`` a
    random choice drawn from (``draw_seed``, the sample's index), so that an epoch's draws depend on neither
    the order of access nor the process (fact.learn.train sets ``draw_seed`` per epoch), otherwise a fixed
    choice per sample key. ``augment`` also rotates the coordinates about the z axis through the origin by
    an angle drawn the same way. The features
    need no change: they are invariant to a rigid motion of the whole pair (entropies, Sinkhorn
    divergence, co-visibility, weights, cloud flag), and the range ||p|| is measured from that origin.
    """

    def __init__(
        self,
        roots: str | Path | Sequence[str | Path],
        *,
        scenes: Collection[str] | None = None,
        n_points: int | None = None,
        augment: bool = False,
        drop_sources: Mapping[str | Path, Collection[str]] | None = None,
    ):
        roots = [Path(roots)] if isinstance(roots, str | Path) else [Path(r) for r in roots]
        if not roots:
            raise FactError("no shard folders given")
        drop = {Path(r): set(v) for r, v in (drop_sources or {}).items()}
        for r, v in drop.items():
            if r not in roots:
                raise FactError("drop_sources names a folder that is not among the data", r)
            if unknown := sorted(v - set(SOURCES)):
                raise FactError(f"unknown item sources {unknown} (known: {', '.join(SOURCES)})", r)
        metas = [read_meta(r) for r in roots]
        for r, m in zip(roots[1:], metas[1:]):
            if m != metas[0]:
                raise FactError(f"shards differ in task, features, points or settings from {roots[0]}", r)
        self.meta = metas[0]
        self.n_points = n_points or self.meta.n_points
        if self.n_points > self.meta.n_points:
            raise FactError(f"n_points {self.n_points} exceeds the shards' {self.meta.n_points}")
        self.augment = augment
        self.draw_seed = 0
        wanted = None if scenes is None else set(scenes)
        parts: list[dict[str, np.ndarray]] = []
        for root in roots:
            for path in shard_files(root):
                arrays = load_shard(path)
                keep = ~np.isin(arrays["source"], list(drop.get(root, ())))
                if wanted is not None:
                    keep &= np.isin(arrays["scene_id"], list(wanted))
                if not keep.all():  # a copy only where rows go
                    arrays = {k: v[keep] for k, v in arrays.items()}
                parts.append(arrays)
        names = ("coords", "features", "eps", "label", "pair", *STR_FIELDS)
        self.arrays = {k: np.concatenate([p[k] for p in parts]) if parts else np.empty(0) for k in names}
        if parts and len(set(self.arrays["key"].tolist())) != len(self):
            raise FactError("duplicate sample keys across shards", roots[0])

    def __len__(self) -> int:
        return len(self.arrays["label"])

    @property
    def labels(self) -> np.ndarray:
        """Class labels (n,) int64."""
        return self.arrays["label"]

    @property
    def scene_ids(self) -> np.ndarray:
        """Scene of each sample (n,) str."""
        return self.arrays["scene_id"]

    def _generator(self, i: int) -> torch.Generator:
        if self.augment:
            return torch.Generator().manual_seed(self.draw_seed * 1_000_003 + i)
        return torch.Generator().manual_seed(zlib.crc32(str(self.arrays["key"][i]).encode()))

    def __getitem__(self, i: int) -> dict:
        coords = torch.from_numpy(self.arrays["coords"][i])
        features = torch.from_numpy(self.arrays["features"][i])
        gen = self._generator(i)
        if self.n_points != self.meta.n_points:
            idx = torch.randperm(self.meta.n_points, generator=gen)[: self.n_points]
            coords, features = coords[idx], features[idx]
        if self.augment:
            coords = coords @ _rotation_z(float(torch.rand((), generator=gen) * 2 * math.pi)).T
        return {
            "coords": coords,
            "features": features,
            "label": int(self.arrays["label"][i]),
            "eps": float(self.arrays["eps"][i]),
            "key": str(self.arrays["key"][i]),
            "scene_id": str(self.arrays["scene_id"][i]),
            "index": i,
        }


def collate(samples: list[dict]) -> dict:
    """Batch of FeatureDataset items: stacked tensors plus lists of keys and scene ids."""
    return {
        "coords": torch.stack([s["coords"] for s in samples]).float(),
        "features": torch.stack([s["features"] for s in samples]).float(),
        "label": torch.tensor([s["label"] for s in samples], dtype=torch.long),
        "eps": torch.tensor([s["eps"] for s in samples], dtype=torch.float32),
        "index": torch.tensor([s["index"] for s in samples], dtype=torch.long),
        "key": [s["key"] for s in samples],
        "scene_id": [s["scene_id"] for s in samples],
    }


def split_scenes(
    scene_ids: Sequence[str], fractions: Sequence[float] = (0.6, 0.15, 0.25), seed: int = 0
) -> tuple[list[str], list[str], list[str]]:
    """Train / validation / test scene lists: whole scenes, shuffled with seed, by the given fractions."""
    unique = sorted(set(str(s) for s in scene_ids))
    f = np.asarray(fractions, dtype=float)
    if f.shape != (3,) or (f < 0).any() or f.sum() <= 0:
        raise FactError(f"split fractions must be three non-negative numbers, got {list(fractions)}")
    f = f / f.sum()
    order = [unique[i] for i in np.random.default_rng(seed).permutation(len(unique))]
    n = len(order)
    n_val = int(round(f[1] * n))
    n_test = int(round(f[2] * n))
    if n >= 3:  # every split with a non-zero fraction gets at least one scene
        n_val, n_test = max(n_val, int(f[1] > 0)), max(n_test, int(f[2] > 0))
    n_train = max(n - n_val - n_test, 0)
    train, val, test = order[:n_train], order[n_train : n_train + n_val], order[n_train + n_val :]
    return sorted(train), sorted(val), sorted(test)
