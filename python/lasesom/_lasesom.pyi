"""Type stubs of the compiled module ``lasesom._lasesom`` (use ``lasesom``)."""

from os import PathLike
from typing import Any, Callable, Dict, List, Optional, Sequence, Tuple, Union

import numpy as np
import numpy.typing as npt

_Path = Union[str, PathLike]
_Floats = npt.ArrayLike  # float32 or float64, any layout
_Input = Union[int, _Floats]  # data-set index or (points, 3) shape

__version__: str

class Poses:
    def __len__(self) -> int: ...
    @property
    def matrices(self) -> npt.NDArray[np.float64]: ...  # (n, 4, 4)
    @property
    def scales(self) -> npt.NDArray[np.float64]: ...  # (n,)

class Model:
    @property
    def kind(self) -> str: ...
    @property
    def latent_dim(self) -> int: ...
    @property
    def points(self) -> int: ...
    @property
    def shape_kind(self) -> str: ...
    @property
    def frame(self) -> str: ...
    @property
    def path(self) -> _Path: ...
    @property
    def data_dir(self) -> Optional[_Path]: ...
    def encode(
        self, shapes: _Floats, return_poses: bool = False
    ) -> Union[npt.NDArray[np.float64], Tuple[npt.NDArray[np.float64], Poses]]: ...
    def decode(self, codes: _Floats, poses: Optional[Poses] = None) -> npt.NDArray[np.float64]: ...
    def jacobian(self, codes: _Floats) -> npt.NDArray[np.float64]: ...
    def metric(self, codes: _Floats) -> npt.NDArray[np.float64]: ...
    def _plan(
        self, start: _Input, target: _Input, steps: int = 20, k: int = 12,
        edge: str = "euclidean", refine: str = "auto", seed: int = 0,
    ) -> Dict[str, Any]: ...
    def _plan_batch(
        self, pairs: Sequence[Tuple[_Input, _Input]], steps: int = 20, k: int = 12,
        edge: str = "euclidean", refine: str = "auto", seed: int = 0, block: int = 64,
    ) -> List[Union[Dict[str, Any], str]]: ...
    def semantic(
        self, start: Optional[int] = None, delta: Optional[float] = None, steps: int = 10,
        seed: int = 0, out: Optional[_Path] = None,
    ) -> Dict[str, Any]: ...
    def classify(
        self, k: Optional[List[int]] = None, folds: int = 5, seed: int = 0,
        out: Optional[_Path] = None,
    ) -> Dict[str, Any]: ...
    def trace(
        self, trajectory: Optional[_Floats] = None, k: int = 12,
        labels: Optional[List[int]] = None,
    ) -> Dict[str, Any]: ...

def load_model(path: _Path, data: Optional[_Path] = None, missing: str = "error") -> Model: ...
def load_dataset(path: _Path, missing: str = "error") -> Dict[str, Any]: ...
def fps(
    points: _Floats, k: int, start: int = 0, precision: Optional[str] = None
) -> npt.NDArray[np.int64]: ...
def chamfer(
    a: _Floats, b: _Floats, reduction: str = "sum", method: str = "auto"
) -> Union[float, npt.NDArray[np.float64]]: ...
def fourier_fit(
    shapes: _Floats, harmonics: int, param: str = "chord-length",
    periodic: str = "forth-and-back", ridge: float = 0.0,
) -> Dict[str, Any]: ...
def train(
    data: _Path, out: _Path, model: str = "pca", features: str = "fourier",
    harmonics: int = 3, latent: Optional[Union[int, str]] = None,
    epochs: Optional[int] = None, batch: Optional[int] = None, lr: Optional[float] = None,
    seed: int = 0, val_fraction: float = 0.1, resume: Optional[_Path] = None,
    pose: Optional[str] = None, pose_scale: Optional[str] = None, missing: str = "error",
    progress: Optional[Callable[[Dict[str, Any]], None]] = None,
) -> Dict[str, Any]: ...
def threads() -> int: ...
def _panic_boundary_check() -> None: ...
