"""Images as the network sees them: any file, mode or camera frame to size × size 8-bit RGB.

`network_input` is the one way an image becomes the network's input, for the importers
(image files, ROS bags) and for a live camera (the ROS node): any Pillow mode to RGB, then
resized (not cropped) to ``size`` x ``size`` with Pillow's antialiased bilinear filter, so a
non-square image is stretched. `camera_image` reads a raw camera frame (``rgb8``, ``bgr8``,
``mono8``, the layout of a ROS ``sensor_msgs/Image``). Every failure (missing file, not an
image, a truncated or corrupt PNG, a frame of the wrong length) becomes one `InputError`
naming it. Many files load in parallel.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np
from PIL import Image

from daor.common.errors import InputError

_CHUNK = 64  # files per task of the process pool
_SERIAL_BELOW = 2 * _CHUNK  # fewer files than this load in this process


def _to_rgb(img: Image.Image) -> Image.Image:
    """Any Pillow mode as 8-bit RGB (16- and 32-bit grey scaled down, alpha dropped)."""
    if img.mode in ("I", "I;16", "I;16B", "I;16L", "I;16N"):
        grey = np.asarray(img, dtype=np.float64) / 257.0
        img = Image.fromarray(np.clip(grey, 0, 255).astype(np.uint8))
    elif img.mode == "F":
        grey = np.asarray(img, dtype=np.float64)
        img = Image.fromarray(np.clip(grey, 0, 255).astype(np.uint8))
    return img if img.mode == "RGB" else img.convert("RGB")


#: Camera encodings `camera_image` reads: channels per pixel, and whether they are BGR.
CAMERA_ENCODINGS = {"rgb8": (3, False), "bgr8": (3, True), "mono8": (1, False)}


def network_input(img: Image.Image, size: int) -> np.ndarray:
    """Any Pillow image as the network's input: (size, size, 3) uint8 RGB."""
    rgb = _to_rgb(img)
    if rgb.size != (size, size):
        rgb = rgb.resize((size, size), Image.Resampling.BILINEAR)
    return np.array(rgb, dtype=np.uint8)  # writable, as torch.as_tensor wants


def camera_image(data: bytes | np.ndarray, height: int, width: int, encoding: str, size: int,
                 step: int | None = None) -> np.ndarray:
    """A raw camera frame (rows of `step` bytes, `encoding` rgb8, bgr8 or mono8) as the
    network's input; InputError for an encoding or a length it cannot read."""
    if encoding not in CAMERA_ENCODINGS:
        raise InputError(f"image encoding {encoding!r} not supported "
                         f"({', '.join(CAMERA_ENCODINGS)})")
    channels, bgr = CAMERA_ENCODINGS[encoding]
    step = step or width * channels
    raw = np.frombuffer(bytes(data), dtype=np.uint8) if not isinstance(data, np.ndarray) \
        else data.reshape(-1).astype(np.uint8, copy=False)
    if height < 1 or width < 1 or step < width * channels or raw.size < height * step:
        raise InputError(f"a {width}×{height} {encoding} image needs {height * max(step, 1)} "
                         f"bytes, got {raw.size}")
    pixels = raw[: height * step].reshape(height, step)[:, : width * channels]
    pixels = pixels.reshape(height, width, channels)
    if bgr:
        pixels = pixels[..., ::-1]
    image = Image.fromarray(np.ascontiguousarray(pixels[..., 0] if channels == 1 else pixels))
    return network_input(image, size)


def load_image(path: str | os.PathLike[str], size: int) -> np.ndarray:
    """One image file as a (size, size, 3) uint8 array; InputError naming the file if unreadable."""
    try:
        with Image.open(path) as img:
            img.load()
            return network_input(img, size)
    except FileNotFoundError:
        raise InputError(f"{path}: no such image file") from None
    except Exception as err:  # Pillow raises many kinds (OSError, SyntaxError, ValueError...)
        raise InputError(f"{path}: not a readable image ({type(err).__name__}: {err})") from None


def _load_chunk(paths: Sequence[str], size: int) -> tuple[np.ndarray | None, str | None]:
    """Worker task: the images of `paths`, or the error message of the first bad file."""
    out = np.empty((len(paths), size, size, 3), dtype=np.uint8)
    try:
        for i, path in enumerate(paths):
            out[i] = load_image(path, size)
    except InputError as err:
        return None, str(err)
    return out, None


def default_workers() -> int:
    """Processes for image loading: the CPUs this process may use, at most 8."""
    try:
        cpus = len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        cpus = os.cpu_count() or 1
    return max(1, min(8, cpus))


def load_images(
    paths: Sequence[str | os.PathLike[str]], size: int, workers: int | None = None
) -> np.ndarray:
    """All `paths` as one (N, size, size, 3) uint8 array, in order; uses a process pool.

    `workers` None means `default_workers()`; 1 (or few files) loads in this process.
    Raises InputError naming the first unreadable file found.
    """
    if size < 1:
        raise InputError(f"image size must be at least 1, got {size}")
    names = [str(Path(p)) for p in paths]
    workers = default_workers() if workers is None else max(1, int(workers))
    if workers == 1 or len(names) < _SERIAL_BELOW:
        results = [_load_chunk(names, size)]
    else:
        chunks = [names[i : i + _CHUNK] for i in range(0, len(names), _CHUNK)]
        with ProcessPoolExecutor(max_workers=workers) as pool:
            results = list(pool.map(_load_chunk, chunks, [size] * len(chunks)))
    for _, error in results:
        if error is not None:
            raise InputError(error)
    arrays = [a for a, _ in results if a is not None]
    return np.concatenate(arrays) if arrays else np.empty((0, size, size, 3), dtype=np.uint8)
