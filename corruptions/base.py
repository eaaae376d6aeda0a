"""What every corruption type shares: the type record, the size rule, checks and fast random fields.

Image convention: uint8 arrays of shape (H, W, 3) in OpenCV's BGR channel order, in and out.

Size rule (documented once, used by every type): parameter tables are written for a *reference
image* of 704x256 pixels (RCT-AD-T's network input, diagonal 749.1 px). Lengths (blur sigmas and
radii, feather widths, flake sizes, noise-pattern cell sizes) are multiplied by
``length_scale(image) = diagonal(image) / 749.1``, so a 1600x900 image gets the same look as a
704x256 one of the same view (at 1600x900 the factor is 2.45). Area fractions (patch coverage),
amplitudes (noise sigma on x/255, brightness shifts, contrast factors) and probabilities are already
size-free and are used as they are. Per-pixel sensor noise is per pixel at every size.

Randomness: each type receives an explicit ``numpy.random.Generator`` and draws the same random
numbers at every severity (severity only scales them), so for one seed the damage is nested: a
higher severity covers, blurs or perturbs at least what a lower one did.

What a type acts on (`CorruptionType.acts_on`): the pixels of one camera image (every type but two),
the timing (which key frame's capture a camera delivers: `lag`) or the calibration (the camera-to-ego
transform the model is given: `extrinsic`). The last two are record faults: their `on_records` stage
moves a camera's source frame or calibration and `fn` only illustrates them on one image; where each
stage runs is `faults.apply_to_frame`.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache
from statistics import NormalDist
from typing import Any, Callable, Optional

import cv2
import numpy as np

REFERENCE_SIZE = (704, 256)  # (W, H) of the image the tables are written for
REFERENCE_DIAGONAL = math.hypot(*REFERENCE_SIZE)  # 749.1 px
SEVERITIES = (1, 2, 3, 4, 5)
FAMILY_ORDER = ("blur", "occlusion", "exposure", "noise", "sensor", "weather", "alignment")
ACTS_ON = ("pixels", "timing", "calibration")   # what a type changes; timing and calibration: record faults

# fn(image (H, W, 3) uint8, parameter of the severity, rng, previous frame or None) -> new image
CorruptionFn = Callable[[np.ndarray, Any, np.random.Generator, Optional[np.ndarray]], np.ndarray]
# on_records(camera (faults.Camera), parameter of the severity, seed) -> the camera with its source frame
# (timing) or calibration offset (calibration) moved; never its pixels
RecordFn = Callable[[Any, Any, np.random.SeedSequence], Any]


@dataclass(frozen=True)
class CorruptionType:
    """One registered type (a registry row): its function and the parameter it uses at each severity 1..5.

    `params[s - 1]` is handed to `fn` at severity s. `unit` says what the parameter is and whether
    it is a reference-image length (scaled by `length_scale`). `random` is False for types whose
    output does not depend on the seed; `all_channels` is True where every one of the three
    channels is changed (noise types: independently per channel).

    `acts_on` (ACTS_ON) is what the type changes in a stream: "pixels" (`fn` is the fault), or
    "timing" / "calibration" (a record fault: `on_records` is the fault, applied to the frame
    records before any image is read, and `fn` its single-image view for `corrupt` and the contact
    sheet). `note` is printed beside a single image corrupted with the type (`rctad corrupt IMAGE`).
    """

    name: str
    family: str
    fn: CorruptionFn
    params: tuple
    unit: str
    summary: str
    random: bool = True
    all_channels: bool = True
    acts_on: str = "pixels"
    on_records: Optional[RecordFn] = None
    note: str = ""

    def __post_init__(self) -> None:
        if len(self.params) != len(SEVERITIES):
            raise ValueError(f"{self.name}: needs {len(SEVERITIES)} parameters, got {len(self.params)}")
        if self.family not in FAMILY_ORDER:
            raise ValueError(f"{self.name}: unknown family {self.family!r}")
        if self.acts_on not in ACTS_ON:
            raise ValueError(f"{self.name}: acts_on must be one of {ACTS_ON}, got {self.acts_on!r}")
        if (self.acts_on == "pixels") != (self.on_records is None):
            raise ValueError(f"{self.name}: a {self.acts_on} type needs on_records exactly when it is a record fault")

    @property
    def stage(self) -> str:
        """The stage of a frame it acts in (`faults.apply_to_frame`): "pixels" or "records"."""
        return "pixels" if self.acts_on == "pixels" else "records"

    def on_image(self, image: np.ndarray, level: int, seed, previous: Optional[np.ndarray] = None) -> np.ndarray:
        """`fn` at `level` on one image, its draws from `numpy.random.default_rng(seed)`. Checks nothing:
        `registry.corrupt` checks a single image's request, a schedule its level where it is parsed."""
        out = self.fn(np.ascontiguousarray(image), self.params[level - 1], np.random.default_rng(seed), previous)
        assert out.shape == image.shape and out.dtype == np.uint8, (self.name, out.shape, out.dtype)
        return out

    def on_camera(self, camera, level: int, seed):
        """`on_records` at `level` on one camera of a frame (`faults.Camera`), a record fault's stage. Checks nothing."""
        return self.on_records(camera, self.params[level - 1], seed)


def length_scale(image: np.ndarray) -> float:
    """diagonal(image) / diagonal(704x256): the factor applied to every reference length."""
    h, w = image.shape[:2]
    return math.hypot(w, h) / REFERENCE_DIAGONAL


def check_image(image: np.ndarray, what: str = "image") -> None:
    """Raise UserError unless `image` is a non-empty uint8 (H, W, 3) array."""
    from rctad.errors import UserError
    if not isinstance(image, np.ndarray) or image.dtype != np.uint8 or image.ndim != 3 or image.shape[2] != 3 \
            or image.shape[0] == 0 or image.shape[1] == 0:
        desc = f"{image.dtype} {image.shape}" if isinstance(image, np.ndarray) else type(image).__name__
        raise UserError(f"{what} must be a non-empty uint8 (H, W, 3) BGR array, got {desc}; convert it first "
                        f"(e.g. cv2.imread gives one)")


@lru_cache(maxsize=1)
def _byte_quantiles() -> np.ndarray:
    """Standard-normal quantiles at (u + 0.5) / 256, rescaled to variance 1/2. (256,) float64"""
    inv = NormalDist().inv_cdf
    q = np.array([inv((u + 0.5) / 256.0) for u in range(256)])
    return q / (np.sqrt(2.0) * q.std())


def random_bytes(rng: np.random.Generator, n: int) -> np.ndarray:
    """n independent uniform bytes from `rng` (drawn as full-range 64-bit integers). (n,) uint8"""
    words = rng.integers(0, np.iinfo(np.uint64).max, size=-(-n // 8), dtype=np.uint64, endpoint=True)
    return words.view(np.uint8)[:n]


def noise_bytes(rng: np.random.Generator, shape: tuple) -> np.ndarray:
    """The random input of one approximately Gaussian value per element: two uniform bytes each.

    A value is q[a] + q[b] with q the 256 normal quantiles scaled to variance 1/2 (`normal_table`):
    mean 0, variance 1, kurtosis 2.96 (normal: 3), P(|z| > 2) = .046 (normal: .046), tails cut at
    4.1 sigma, every element independent. Looked up with cv2.LUT strip by strip it is 3-4x faster
    than `rng.standard_normal` at 1600x900x3, which keeps the noise types well under 40 ms.
    (2, *shape) uint8
    """
    return random_bytes(rng, 2 * int(np.prod(shape))).reshape((2,) + tuple(shape))


def normal_table(sigma: float = 1.0, dtype=np.float32) -> np.ndarray:
    """sigma * q: the per-byte half of a Gaussian value (see `noise_bytes`); int tables rounded. (256,)"""
    t = _byte_quantiles() * sigma
    return (np.rint(t) if np.issubdtype(dtype, np.integer) else t).astype(dtype)


def strips(height: int, width: int) -> list[slice]:
    """Row slices of ~64 K values each: chained per-pixel ops on one strip stay in the CPU cache."""
    rows = max(4, (1 << 16) // max(1, 3 * width))
    return [slice(r, min(height, r + rows)) for r in range(0, height, rows)]


def standard_normal(rng: np.random.Generator, shape: tuple) -> np.ndarray:
    """An approximately standard-normal float32 field (see `noise_bytes`). shape f32"""
    ab = noise_bytes(rng, shape)
    table = normal_table()
    return cv2.add(cv2.LUT(ab[0], table), cv2.LUT(ab[1], table))


def blend(image: np.ndarray, colour, alpha: np.ndarray) -> np.ndarray:
    """image * (1 - alpha) + colour * alpha per pixel (all three channels).

    `colour`: a BGR triple or an image like `image`; `alpha`: (H, W) float32 in [0, 1].
    """
    if not isinstance(colour, np.ndarray) or colour.shape != image.shape:
        colour = np.broadcast_to(np.asarray(colour, np.uint8), image.shape).copy()  # (H, W, 3)
    alpha = np.ascontiguousarray(alpha, dtype=np.float32)
    return cv2.blendLinear(image, colour, 1.0 - alpha, alpha)


def at_working_scale(image: np.ndarray, factor: int, fn: Callable[[np.ndarray], np.ndarray]) -> np.ndarray:
    """Apply a smoothing `fn` at 1/factor resolution (area downscale, linear upscale back).

    Used only where `fn` removes everything above the lower resolution's Nyquist frequency
    (large blur kernels), so the result matches the full-resolution filter closely (tests assert
    the PSNR) at a fraction of the cost. factor 1 applies `fn` directly.
    """
    if factor <= 1:
        return fn(image)
    h, w = image.shape[:2]
    small = cv2.resize(image, (max(1, round(w / factor)), max(1, round(h / factor))), interpolation=cv2.INTER_AREA)
    return cv2.resize(fn(small), (w, h), interpolation=cv2.INTER_LINEAR)
