"""lasesom: latent and semantic representations of soft objects.

A Python face over the Rust library: load a trained model, encode shapes to
latent codes, decode codes to shapes, plan deformations along geodesics of the
learned shape manifold, analyse and classify. numpy in, numpy out: shapes are
``(points, 3)`` or ``(shapes, points, 3)`` arrays in metres, codes ``(k,)`` or
``(n, k)``; float32 or float64 of any memory layout is accepted, results are
float64. Every computing call releases the GIL.

Errors are exceptions carrying the library's message: ``ValueError`` for bad
input, ``OSError`` for files, ``RuntimeError`` for a computation that failed.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Dict, List, Optional, Sequence, Union

import numpy as np

from . import _lasesom
from ._lasesom import Poses, chamfer, fourier_fit, fps, threads

__version__ = _lasesom.__version__

__all__ = [
    "Model",
    "Plan",
    "PlanMethod",
    "Dataset",
    "Poses",
    "load_model",
    "load_dataset",
    "train",
    "fps",
    "chamfer",
    "fourier_fit",
    "threads",
]

# Servo: `lasesom.Servo(model, target, ...)` will wrap the shape servo of the
# control crate once that exists; it is not part of this release.


def _arrays(obj):
    """The library's matrices (``{"rows", "cols", "data"}`` in its JSON) as arrays."""
    if isinstance(obj, dict):
        if set(obj) == {"rows", "cols", "data"}:
            return np.asarray(obj["data"], dtype=np.float64).reshape(obj["rows"], obj["cols"])
        return {k: _arrays(v) for k, v in obj.items()}
    if isinstance(obj, list):
        return [_arrays(v) for v in obj]
    return obj


@dataclass(frozen=True)
class PlanMethod:
    """One path of a plan: ``shapes`` ``(N+1, points, 3)`` in the world,
    ``codes`` ``(N+1, k)``, its manifold ``length`` (metres), ``energy``,
    ``latent_length`` and the class of every shape."""

    name: str
    shapes: np.ndarray
    codes: np.ndarray
    length: float
    energy: float
    latent_length: float
    classes: List[int]


@dataclass(frozen=True)
class Plan:
    """A plan from a start to a target (Algorithm 3).

    ``shapes``/``codes`` are the chosen ``method``'s (default ``"geodesic"``);
    ``lengths`` holds every method's manifold length; ``methods`` every path
    (``linear``, ``shortest-path``, ``geodesic``, ``geodesic-from-graph``);
    ``report`` the planner's whole report (as in ``plan.json``).
    """

    method: str
    methods: Dict[str, PlanMethod]
    report: Dict[str, Any]
    placement: Dict[str, Any]
    input_checks: List[Dict[str, Any]]
    far_off_code: bool

    @property
    def shapes(self) -> np.ndarray:
        return self.methods[self.method].shapes

    @property
    def codes(self) -> np.ndarray:
        return self.methods[self.method].codes

    @property
    def lengths(self) -> Dict[str, float]:
        return {name: m.length for name, m in self.methods.items()}

    @classmethod
    def _from(cls, d: Dict[str, Any], method: str) -> "Plan":
        methods = {name: PlanMethod(name=name, **m) for name, m in d["methods"].items()}
        if method not in methods:
            raise ValueError(
                f"method={method!r}: this plan has {sorted(methods)}"
            )
        return cls(
            method=method,
            methods=methods,
            report=_arrays(d["report"]),
            placement=d["placement"],
            input_checks=d["input_checks"],
            far_off_code=d["far_off_code"],
        )


@dataclass(frozen=True)
class Dataset:
    """A data-set folder: ``shapes`` ``(p, q, 3)`` (markers) or a list of
    ``(nᵢ, 3)`` clouds, optional ``labels``/``groups`` ``(p,)``, ``classes``
    names, and the recorded ``trajectory`` (dict of ``shapes``, ``labels``,
    ``episode``) when there is one."""

    path: str
    kind: str
    shapes: Union[np.ndarray, List[np.ndarray]]
    labels: Optional[np.ndarray]
    groups: Optional[np.ndarray]
    classes: Optional[List[str]]
    frame_names: Optional[List[str]]
    fingerprint: str
    trajectory: Optional[Dict[str, Any]]
    missing: Dict[str, Any] = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.shapes)


def load_dataset(path, missing: str = "error") -> Dataset:
    """Loads and validates a data-set folder (``missing``: ``"error"``,
    ``"drop"`` or ``"fill"``, as the commands' ``--missing``)."""
    d = _lasesom.load_dataset(path, missing)
    d["path"] = str(d["path"])
    return Dataset(**d)


class Model:
    """A trained model loaded from its checkpoint folder (see ``load_model``)."""

    __slots__ = ("_m",)

    def __init__(self, inner: "_lasesom.Model"):
        self._m = inner

    def __repr__(self) -> str:
        return repr(self._m)

    @property
    def kind(self) -> str:
        """``"pca"``, ``"marker-ae"`` or ``"pointnet-ae"``."""
        return self._m.kind

    @property
    def latent_dim(self) -> int:
        """Size ``k`` of the codes."""
        return self._m.latent_dim

    @property
    def points(self) -> int:
        """Points per decoded shape."""
        return self._m.points

    @property
    def shape_kind(self) -> str:
        """``"markers"`` or ``"cloud"``."""
        return self._m.shape_kind

    @property
    def frame(self) -> str:
        """The frame decoded shapes are in (the model frame)."""
        return self._m.frame

    @property
    def path(self):
        return self._m.path

    @property
    def data_dir(self):
        """The data set that plans, ``semantic``, ``classify`` and ``trace`` use."""
        return self._m.data_dir

    def encode(self, shapes, return_poses: bool = False):
        """Shapes (world frame, metres) ``(points, 3)`` → ``(k,)`` or
        ``(p, points, 3)`` → ``(p, k)``; with ``return_poses=True`` also their
        world ``Poses``, which ``decode`` puts back."""
        return self._m.encode(shapes, return_poses)

    def decode(self, codes, poses: Optional[Poses] = None) -> np.ndarray:
        """Codes ``(k,)``/``(n, k)`` → shapes ``(points, 3)``/``(n, points, 3)``
        in the model frame, or in the world with one pose per code."""
        return self._m.decode(codes, poses)

    def jacobian(self, codes) -> np.ndarray:
        """``∂g/∂z``: ``(k,)`` → ``(3·points, k)``; ``(n, k)`` → ``(n, 3·points, k)``."""
        return self._m.jacobian(codes)

    def metric(self, codes) -> np.ndarray:
        """``G(z) = JᵀJ``: ``(k,)`` → ``(k, k)``; ``(n, k)`` → ``(n, k, k)``."""
        return self._m.metric(codes)

    def plan(
        self,
        start,
        target,
        steps: int = 20,
        method: str = "geodesic",
        k: int = 12,
        edge: str = "euclidean",
        refine: str = "auto",
        seed: int = 0,
    ) -> Plan:
        """Plans a deformation from ``start`` to ``target`` (each a data-set index
        or a shape ``(points, 3)`` in the world), as ``lasesom-plan plan``.
        ``steps`` segments per path; ``method`` picks ``Plan.shapes``/``codes``;
        ``edge``: ``"euclidean"`` or ``"riemannian"`` graph edges; ``refine``:
        ``"auto"``, ``"always"`` or ``"never"``."""
        d = self._m._plan(start, target, steps, k, edge, refine, seed)
        return Plan._from(d, method)

    def plan_batch(
        self,
        pairs,
        steps: int = 20,
        method: str = "geodesic",
        k: int = 12,
        edge: str = "euclidean",
        refine: str = "auto",
        seed: int = 0,
        block: int = 64,
    ) -> List[Union[Plan, str]]:
        """Plans many pairs (an ``(n, 2)`` integer array of data-set indices, or a
        sequence of ``(start, target)``) with one kNN graph and the lock-step
        batch solver, as ``lasesom-plan batch``. Returns one ``Plan`` per pair,
        or the error message (a ``str``) of a pair that failed."""
        if isinstance(pairs, np.ndarray) and pairs.ndim == 2 and pairs.dtype.kind in "iu":
            pairs = pairs.tolist()
        out = self._m._plan_batch(pairs, steps, k, edge, refine, seed, block)
        return [Plan._from(d, method) if isinstance(d, dict) else d for d in out]

    def semantic(self, start: Optional[int] = None, delta: Optional[float] = None,
                 steps: int = 10, seed: int = 0, out=None) -> Dict[str, Any]:
        """Semantic feature analysis (Algorithm 2), as ``lasesom-plan semantic``;
        ``out`` (a folder) also receives the command's files."""
        return self._m.semantic(start, delta, steps, seed, out)

    def classify(self, k: Optional[Sequence[int]] = None, folds: int = 5,
                 seed: int = 0, out=None) -> Dict[str, Any]:
        """kNN cross-validation in feature and latent space (random and group
        folds), as ``lasesom-plan classify``; ``k`` the k values (default 1..30)."""
        return self._m.classify(None if k is None else list(k), folds, seed, out)

    def trace(self, trajectory=None, k: int = 12,
              labels: Optional[Sequence[int]] = None) -> Dict[str, Any]:
        """Semantic deformation trace of ``trajectory`` ``(t, points, 3)``
        (default: the data set's recorded one), as ``lasesom-plan trace``."""
        return _arrays(self._m.trace(trajectory, k, None if labels is None else list(labels)))


def load_model(path, data=None, missing: str = "error") -> Model:
    """Loads a checkpoint folder. ``data``: the data set that plans and the
    other data-set calls use (default the bundled set for the model's kind);
    ``missing``: the missing-marker policy (``"error"``, ``"drop"``, ``"fill"``)."""
    return Model(_lasesom.load_model(path, data, missing))


def train(data, out, model: str = "pca", *, progress=None, **config) -> Dict[str, Any]:
    """Trains ``model`` (``"pca"``, ``"marker-ae"``, ``"pointnet-ae"``) on the
    data-set folder ``data`` and writes the checkpoint folder ``out``, as
    ``lasesom-train``. ``config``: ``features``, ``harmonics``, ``latent``
    (int, or ``"auto:0.95"`` for PCA), ``epochs``, ``batch``, ``lr``, ``seed``,
    ``val_fraction``, ``resume`` (a folder), ``pose``, ``pose_scale``,
    ``missing``. ``progress(event)`` gets a dict per event; ``progress="tqdm"``
    shows a tqdm bar. Ctrl-C leaves a resumable checkpoint (``resume=out``)."""
    if progress == "tqdm":
        progress = _TqdmProgress()
    try:
        return _lasesom.train(data, out, model, progress=progress, **config)
    finally:
        if isinstance(progress, _TqdmProgress):
            progress.close()


class _TqdmProgress:
    """A tqdm bar over the training batches (tqdm is optional)."""

    def __init__(self):
        from tqdm import tqdm  # noqa: F401  (fails early when tqdm is missing)

        self._bar = None

    def __call__(self, ev: Dict[str, Any]) -> None:
        from tqdm import tqdm

        if ev["event"] == "started":
            total = (ev["epochs"] + 1 - ev["start_epoch"]) * ev["batches_per_epoch"]
            self._bar = tqdm(total=total, unit="batch")
        elif ev["event"] == "batch" and self._bar is not None:
            self._bar.update(1)
            self._bar.set_postfix(epoch=ev["epoch"], loss=f"{ev['loss']:.4e}")

    def close(self) -> None:
        if self._bar is not None:
            self._bar.close()
