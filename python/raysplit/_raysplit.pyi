# Typed stub of the compiled module; checked against it by python/tests/test_process.py.

import os
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
import numpy.typing as npt
from typing_extensions import TypeAlias

REFERENCE_TOLERANCE: float

Vec3: TypeAlias = Sequence[float]
Bounds: TypeAlias = tuple[tuple[float, float, float], tuple[float, float, float]]

class Volume:
    def __init__(
        self,
        data: npt.ArrayLike,
        *,
        spacing: Vec3 | None = ...,
        origin: Vec3 | None = ...,
        nan_value: float | None = ...,
    ) -> None: ...
    @staticmethod
    def load(
        path: str | os.PathLike[str],
        *,
        series: str | None = ...,
        spacing: Vec3 | None = ...,
        origin: Vec3 | None = ...,
        nan_value: float | None = ...,
    ) -> Volume: ...
    @property
    def data(self) -> np.ndarray: ...
    @property
    def shape(self) -> tuple[int, int, int]: ...
    @property
    def spacing(self) -> tuple[float, float, float]: ...
    @property
    def origin(self) -> tuple[float, float, float]: ...
    @property
    def dtype(self) -> str: ...
    @property
    def value_range(self) -> tuple[float, float]: ...
    @property
    def nan_count(self) -> int: ...
    @property
    def bounds(self) -> Bounds: ...
    @property
    def copied(self) -> bool: ...
    def background(self) -> tuple[float, float] | None: ...

def marschner_lobb(n: int, *, fm: float = ..., alpha: float = ...) -> Volume: ...

class TransferFunction:
    def __init__(
        self,
        *,
        density: Sequence[float],
        absorption: Sequence[float],
        color: Sequence[Vec3],
        opacity_scale: float = ...,
    ) -> None: ...
    @staticmethod
    def from_axes(
        *, absorption: Sequence[tuple[float, float]], color: Sequence[tuple[float, Vec3]], opacity_scale: float = ...
    ) -> TransferFunction: ...
    @staticmethod
    def peaks(
        centers: Sequence[float] | float,
        width: float,
        absorption: Sequence[float] | float,
        colors: Sequence[Vec3] | Vec3,
        *,
        opacity_scale: float = ...,
    ) -> TransferFunction: ...
    @staticmethod
    def auto(volume: Volume, colormap: str = ..., *, opacity_scale: float = ...) -> TransferFunction: ...
    @staticmethod
    def auto_from_histogram(
        counts: Sequence[int],
        range: tuple[float, float],
        bounds: tuple[Sequence[float], Sequence[float]],
        colormap: str = ...,
        *,
        opacity_scale: float = ...,
    ) -> TransferFunction: ...
    @staticmethod
    def from_colormap(
        name: str,
        *,
        range: tuple[float, float],
        absorption: tuple[float, float] = ...,
        samples: int = ...,
        opacity_scale: float = ...,
    ) -> TransferFunction: ...
    @property
    def density(self) -> list[float]: ...
    @property
    def absorption(self) -> list[float]: ...
    @property
    def color(self) -> list[tuple[float, float, float]]: ...
    @property
    def opacity_scale(self) -> float: ...
    def sigma(self, v: float) -> float: ...
    def rgb(self, v: float) -> tuple[float, float, float]: ...

class Camera:
    def __init__(
        self, *, eye: Vec3, target: Vec3, up: Vec3 | None = ..., fov_y: float = ..., width: int = ..., height: int = ...
    ) -> None: ...
    @staticmethod
    def orthographic(
        *, eye: Vec3, target: Vec3, view_height: float, up: Vec3 | None = ..., width: int = ..., height: int = ...
    ) -> Camera: ...
    @staticmethod
    def orbit(
        volume: Volume,
        yaw: float = ...,
        pitch: float = ...,
        *,
        distance: float | None = ...,
        fov_y: float = ...,
        width: int = ...,
        height: int = ...,
    ) -> Camera: ...
    def ray(self, x: int, y: int) -> tuple[tuple[float, float, float], tuple[float, float, float]]: ...
    def rays(self) -> tuple[np.ndarray, np.ndarray]: ...
    @property
    def width(self) -> int: ...
    @property
    def height(self) -> int: ...
    @property
    def eye(self) -> tuple[float, float, float]: ...
    @property
    def target(self) -> tuple[float, float, float]: ...
    @property
    def up(self) -> tuple[float, float, float]: ...
    @property
    def fov_y(self) -> float | None: ...
    @property
    def view_height(self) -> float | None: ...

def render(
    volume: Volume,
    tf: TransferFunction,
    camera: Camera,
    *,
    method: str = ...,
    tolerance: float = ...,
    step: float = ...,
    quadrature: str | None = ...,
    samples: int | None = ...,
    precision: str = ...,
    emission: str = ...,
    threads: int | None = ...,
    backend: str = ...,
    table_size: int = ...,
    isovalues: Sequence[float] | None = ...,
    iso_colors: Sequence[Sequence[float]] | None = ...,
    shading: bool | dict[str, float] | None = ...,
    si_stepping: bool = ...,
    skip_empty: bool = ...,
    simd: bool = ...,
) -> npt.NDArray[np.float32]: ...
def integrate_rays(
    volume: Volume,
    tf: TransferFunction,
    origins: npt.ArrayLike,
    directions: npt.ArrayLike,
    *,
    method: str = ...,
    tolerance: float = ...,
    step: float = ...,
    quadrature: str | None = ...,
    samples: int | None = ...,
    precision: str = ...,
    emission: str = ...,
    threads: int | None = ...,
    backend: str = ...,
    table_size: int = ...,
    isovalues: Sequence[float] | None = ...,
    iso_colors: Sequence[Sequence[float]] | None = ...,
    shading: bool | dict[str, float] | None = ...,
    si_stepping: bool = ...,
    skip_empty: bool = ...,
    simd: bool = ...,
) -> npt.NDArray[np.float64]: ...
def integrate_brick(
    brick: Volume,
    tf: TransferFunction,
    camera: Camera,
    *,
    offset: tuple[int, int, int],
    shape: tuple[int, int, int],
    origin: Sequence[float] | None = ...,
    spacing: Sequence[float] | None = ...,
    pixels: npt.ArrayLike | None = ...,
    state: npt.ArrayLike | None = ...,
    method: str = ...,
    tolerance: float = ...,
    quadrature: str | None = ...,
    samples: int | None = ...,
    precision: str = ...,
    emission: str = ...,
    threads: int | None = ...,
    skip_empty: bool = ...,
) -> npt.NDArray[np.float64]: ...
def render_certified(
    volume: Volume,
    tf: TransferFunction,
    camera: Camera,
    *,
    bits: int = ...,
    background: tuple[float, float, float] = ...,
    method: str = ...,
    tolerance: float = ...,
    step: float = ...,
    quadrature: str | None = ...,
    samples: int | None = ...,
    precision: str = ...,
    emission: str = ...,
    threads: int | None = ...,
    backend: str = ...,
    shading: bool | dict[str, float] | None = ...,
    skip_empty: bool = ...,
    simd: bool = ...,
) -> tuple[npt.NDArray[Any], dict[str, Any]]: ...
def to_srgb8(img: npt.ArrayLike, background: tuple[float, float, float] = ...) -> npt.NDArray[np.uint8]: ...
def save_image(
    path: str | os.PathLike[str], img: npt.ArrayLike, *, background: tuple[float, float, float] = ..., bits: int = ...
) -> None: ...
def load_scene(
    path: str | os.PathLike[str] | None = ..., *, size: tuple[int, int] | None = ..., series: str | None = ...
) -> tuple[Volume, TransferFunction, Camera, dict[str, Any]]: ...
def render_vjp(
    volume: Volume,
    tf: TransferFunction,
    camera: Camera,
    cotangent: npt.ArrayLike,
    *,
    method: str = ...,
    tolerance: float = ...,
    quadrature: str | None = ...,
    samples: int | None = ...,
    precision: str = ...,
    emission: str = ...,
    threads: int | None = ...,
    backend: str = ...,
    shading: bool | dict[str, float] | None = ...,
    skip_empty: bool = ...,
    simd: bool = ...,
    progress: Callable[[int, int], object] | None = ...,
    wrt: str | Sequence[str] | None = ...,
) -> Gradients: ...
def integrate_rays_vjp(
    volume: Volume,
    tf: TransferFunction,
    origins: npt.ArrayLike,
    directions: npt.ArrayLike,
    cotangent: npt.ArrayLike,
    *,
    method: str = ...,
    tolerance: float = ...,
    quadrature: str | None = ...,
    samples: int | None = ...,
    precision: str = ...,
    emission: str = ...,
    threads: int | None = ...,
    backend: str = ...,
    shading: bool | dict[str, float] | None = ...,
    skip_empty: bool = ...,
    simd: bool = ...,
    progress: Callable[[int, int], object] | None = ...,
    wrt: str | Sequence[str] | None = ...,
) -> Gradients: ...

class Gradients:
    @property
    def value(self) -> npt.NDArray[Any]: ...
    # A group the call's `wrt` left out is None.
    @property
    def volume(self) -> npt.NDArray[np.float64] | None: ...
    @property
    def density(self) -> npt.NDArray[np.float64] | None: ...
    @property
    def absorption(self) -> npt.NDArray[np.float64] | None: ...
    @property
    def color(self) -> npt.NDArray[np.float64] | None: ...
    @property
    def opacity_scale(self) -> float | None: ...
    @property
    def origins(self) -> npt.NDArray[np.float64] | None: ...
    @property
    def directions(self) -> npt.NDArray[np.float64] | None: ...

def cpu_info() -> str:
    """The vector path CPU renders take: ``avx512``, ``avx2``, ``neon`` or ``scalar``."""
    ...

def _limit_vector_path(name: str) -> str: ...
def gpu_info() -> str: ...
def _viewer_asset(name: str) -> str: ...

class _Viewer:
    def __init__(
        self,
        volume: Volume,
        tf: TransferFunction,
        camera: Camera,
        *,
        method: str = ...,
        tolerance: float = ...,
        step: float = ...,
        quadrature: str | None = ...,
        samples: int | None = ...,
        shading: bool | dict[str, float] | None = ...,
        background: tuple[float, float, float] = ...,
        backend: str = ...,
        host: str = ...,
        port: int = ...,
        preview_pixels: int = ...,
        serve: bool = ...,
    ) -> None: ...
    @staticmethod
    def open(
        path: str | os.PathLike[str] | None = ...,
        *,
        tf: str | os.PathLike[str] | None = ...,
        colormap: str | None = ...,
        nan_value: float | None = ...,
        series: str | None = ...,
        backend: str = ...,
        host: str = ...,
        port: int = ...,
        preview_pixels: int = ...,
    ) -> _Viewer: ...
    @property
    def url(self) -> str | None: ...
    def scene_json(self) -> str: ...
    def histogram_json(self) -> str: ...
    def next_frame(self, after: int, timeout: float = ...) -> tuple[int, bool, bytes, str] | None: ...
    def save_png(self) -> bytes: ...
    def update_json(self, patch: str) -> str: ...
    def set_tf(self, tf: TransferFunction) -> str: ...
    def set_camera(self, camera: Camera) -> str: ...
    def snapshot(self) -> npt.NDArray[np.float32]: ...
    def close(self) -> None: ...
