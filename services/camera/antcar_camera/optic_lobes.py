"""Optic lobes: from a fisheye frame to the projection-neuron (PN) vector of the mushroom body.

Image convention (every service relies on it)
---------------------------------------------
Frames are RGB ``uint8`` arrays of shape (H, W, 3). The lens is an equidistant fisheye looking
straight up: the zenith is at the centre of the image circle, the distance from the centre is
proportional to the zenith angle, and the edge of the circle is 110 degrees from the zenith (a 220
degree field of view, i.e. 20 degrees below the horizon all round), covering the full 360 degrees of
azimuth. The robot frame is REP-103: x forward, y left, yaw counter-clockwise positive. In the
image the robot's forward direction is UP (towards row 0) and the robot's left is image LEFT, so a
direction at azimuth ``alpha`` (relative to the heading, left positive) and zenith angle ``z`` is at

    u = cx - rho(z) * sin(alpha),    v = cy - rho(z) * cos(alpha),    rho(z) = R_img * z / 110 deg

where (u, v) = (column, row) and (cx, cy) is the circle's centre. The image is thus oriented
like a map of the surroundings seen from above with the heading up (not like the view of someone
lying under the lens looking up, which is its mirror image).

Yaw and image rotation: when the robot turns left by ``d`` (yaw += d) a landmark's relative azimuth
decreases by ``d``. A landmark on the left (alpha = 90 deg, image left) moves towards the front
(image top): on screen (rows down) the content turns CLOCKWISE by ``d``. `rotate_yaw` implements
exactly this, so ``rotate_yaw(view_at(h), d)`` approximates ``view_at(h + d)``.

Pipeline (`OpticLobes.process`): crop the fisheye circle's bounding square -> one colour channel
-> Gaussian low-pass -> area downsample to R x R (cv2.INTER_AREA) -> Sobel gradient magnitude
-> disk mask -> flattened float32 PN vector. This module needs only numpy and OpenCV so it runs
on the Raspberry Pi.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from antcar.pn_code import NORMALISATIONS, PNCode, disk_mask

CHANNELS = {"red": 0, "green": 1, "blue": 2}
# OpenCV's Python wrapper accepts at most this many channels per array; batches are stacked along
# the channel axis in chunks of this size so one cv2 call filters many frames at once.
_CV_MAX_CHANNELS = 128
_CV_AREA_MAX_CHANNELS = 4
# Stacking pays off for small (simulated) frames only: measured 3x faster than one frame at a
# time for 64 px frames, even at 96 px, and 1.4-3x slower from 128 px up (memory traffic).
_STACK_MAX_SIDE = 96


@dataclass(frozen=True)
class OpticLobeConfig:
    """Settings of the optic lobes.

    channel: "green" (default; the paper uses the green channel, where sky/vegetation contrast
        is strong), "red", "blue" or "gray" (luma).
    fov_deg: field of view of the image circle, edge to edge (220 for the robot's lens).
    deg_per_px: visual angle of one output pixel; the paper's resolution r (7 deg/px).
    blur_sigma_deg: standard deviation of the Gaussian low-pass, in degrees of visual angle, so it
        means the same thing for a 64 px simulated frame and a 480 px camera frame. The default,
        half an output pixel (3.5 deg), removes detail finer than the PN grid before the area
        downsample (which alone is a box filter and aliases). 0 disables the blur.
    mask_outer, mask_inner: radii of the kept annulus as fractions of R/2. A full disk
        (outer 1.0, inner 0.0) of a 32 x 32 image keeps 812 pixels (pixel centres within R/2 of
        the centre; ~pi * 16^2 = 804), while the paper reports 750 PNs. The default outer 0.97
        keeps 756 pixels: it drops the outermost ring, whose Sobel response is dominated by the
        black border of the image circle (the same edge in every view, so no information). Inner
        0.0 keeps the zenith.
    circle: (cx, cy, radius) of the fisheye image circle in input pixels, centre in pixel-centre
        coordinates (the top-left pixel's centre is (0, 0)); None = the inscribed circle of the
        frame. The camera service calibrates it; simulated frames use the default.
    normalisation: what is done to each PN vector after masking. "none" (default) keeps the
        gradient magnitudes. "ring" z-scores every ring of PNs at the same distance from the
        centre (the same elevation; rings are the pixel-centre radii rounded to whole pixels)
        separately, per view: the distant skyline gives the strongest gradients at every
        heading, so without it the same Kenyon cells win in every view; within a ring only the
        azimuthal pattern is left, and a yaw rotation only permutes it. A ring without contrast
        (or of one pixel, the zenith) gives zeros. Added for Experiment 1 (docs/exp1.md).
    """

    channel: str = "green"
    fov_deg: float = 220.0
    deg_per_px: float = 7.0
    blur_sigma_deg: float = 3.5
    mask_outer: float = 0.97
    mask_inner: float = 0.0
    circle: tuple[float, float, float] | None = None
    normalisation: str = "none"

    def __post_init__(self) -> None:
        if self.channel not in (*CHANNELS, "gray"):
            raise ValueError(
                f"OpticLobeConfig.channel={self.channel!r}; choose red, green, blue or gray"
            )
        if not 0 < self.fov_deg <= 360:
            raise ValueError(f"OpticLobeConfig.fov_deg={self.fov_deg} must be in (0, 360]")
        if not self.deg_per_px > 0:
            raise ValueError(f"OpticLobeConfig.deg_per_px={self.deg_per_px} must be > 0")
        if self.blur_sigma_deg < 0:
            raise ValueError(f"OpticLobeConfig.blur_sigma_deg={self.blur_sigma_deg} must be >= 0")
        if not 0 <= self.mask_inner < self.mask_outer:
            raise ValueError(
                f"OpticLobeConfig mask radii inner={self.mask_inner}, outer={self.mask_outer}: "
                "need 0 <= inner < outer"
            )
        if self.normalisation not in NORMALISATIONS:
            raise ValueError(f"OpticLobeConfig.normalisation={self.normalisation!r}; choose "
                             f"{' or '.join(NORMALISATIONS)}")
        if self.circle is not None and (len(self.circle) != 3 or not self.circle[2] > 0):
            raise ValueError(f"OpticLobeConfig.circle={self.circle!r} must be (cx, cy, radius>0)")

    @property
    def resolution(self) -> int:
        """R, the side of the PN image: fov / deg_per_px rounded UP, so that no output pixel
        spans more than deg_per_px (220/7 = 31.4 -> 32, as in the paper; 220/5 = 44 -> 44)."""
        # The tolerance keeps float noise in exact quotients (220/5) from rounding up.
        return max(1, math.ceil(self.fov_deg / self.deg_per_px - 1e-9))

    @property
    def n_pn(self) -> int:
        """Number of projection neurons (pixels kept by the mask)."""
        return self.pn_code().n_pn

    def pn_code(self) -> PNCode:
        return PNCode(self.resolution, self.channel, self.normalisation, self.mask_outer,
                      self.mask_inner)

    def thumbnail_fields(self) -> dict:
        """The `Thumbnail` fields that describe these optic lobes (everything but the view)."""
        return {"deg_per_px": self.deg_per_px, "fov_deg": self.fov_deg, "channel": self.channel,
                "normalisation": self.normalisation, "mask_outer": self.mask_outer,
                "mask_inner": self.mask_inner}


def crop_circle(
    frame: np.ndarray, circle: tuple[float, float, float] | None = None, row_axis: int = 0
) -> np.ndarray:
    """The bounding square of the fisheye circle (zero-padded where the circle leaves the frame).

    ``circle`` is (cx, cy, radius) with the centre in pixel-centre coordinates; None = the
    inscribed circle. Rows are axis ``row_axis`` and columns the next axis, so (H, W, C) frames
    use 0 and (B, H, W) stacks use 1.
    """
    h, w = frame.shape[row_axis], frame.shape[row_axis + 1]
    cx, cy, radius = ((w - 1) / 2.0, (h - 1) / 2.0, min(h, w) / 2.0) if circle is None else circle
    side = max(1, round(2 * radius))
    # Pixel centres are integers, so a circle centred at cx spans cx - r + 0.5 .. cx + r + 0.5.
    x0 = round(cx + 0.5 - side / 2.0)
    y0 = round(cy + 0.5 - side / 2.0)
    pad = [(0, 0)] * frame.ndim
    pad[row_axis] = (max(0, -y0), max(0, y0 + side - h))
    pad[row_axis + 1] = (max(0, -x0), max(0, x0 + side - w))
    if any(p != (0, 0) for p in pad):
        frame = np.pad(frame, pad)
        x0 += pad[row_axis + 1][0]
        y0 += pad[row_axis][0]
    index = [slice(None)] * frame.ndim
    index[row_axis] = slice(y0, y0 + side)
    index[row_axis + 1] = slice(x0, x0 + side)
    return frame[tuple(index)]


class OpticLobes:
    """Turns fisheye frames into PN vectors (see the module docstring for the pipeline)."""

    def __init__(self, config: OpticLobeConfig | None = None) -> None:
        self.config = config or OpticLobeConfig()
        self.resolution = self.config.resolution
        self.mask = disk_mask(self.resolution, self.config.mask_outer, self.config.mask_inner)
        self.n_pn = int(self.mask.sum())
        self._rings = _ring_members(self.mask) if self.config.normalisation == "ring" else None

    def process(self, frame: np.ndarray) -> np.ndarray:
        """PN vector, float32 (n_pn,), of one RGB (H, W, 3) or single-channel (H, W) frame."""
        frame = np.asarray(frame)
        if frame.ndim not in (2, 3):
            raise ValueError(f"frame must be (H, W, 3) or (H, W); got shape {frame.shape}")
        return self.process_batch(frame[None])[0]

    def process_batch(self, frames: np.ndarray) -> np.ndarray:
        """PN vectors, float32 (B, n_pn), of frames (B, H, W, 3) RGB or (B, H, W) one channel.

        Small frames (simulated, <= 96 px) are stacked along OpenCV's channel axis so each
        filter runs once per chunk of 128 frames; camera-sized frames go one at a time.
        """
        pns = self.thumbnails(frames)[:, self.mask]
        return pns if self._rings is None else _ring_zscore(pns, self._rings)

    def thumbnails(self, frames: np.ndarray) -> np.ndarray:
        """The R x R gradient-magnitude images, float32 (B, R, R), before masking."""
        frames = np.asarray(frames)
        if frames.ndim == 4 and frames.shape[-1] == 3:
            channel = self._channel(frames)
        elif frames.ndim == 3:
            channel = frames
        else:
            raise ValueError(f"frames must be (B, H, W, 3) or (B, H, W); got shape {frames.shape}")
        square = crop_circle(channel, self.config.circle, row_axis=1)
        side = square.shape[-1]
        if side < self.resolution:
            raise ValueError(
                f"fisheye circle of {side} px is smaller than the PN resolution {self.resolution}"
            )
        scale = 1.0 / 255.0 if square.dtype == np.uint8 else 1.0
        sigma_px = self.config.blur_sigma_deg * side / self.config.fov_deg
        chunk = _CV_MAX_CHANNELS if side <= _STACK_MAX_SIDE else 1
        if side % self.resolution:
            # INTER_AREA by a non-integer factor (64 px -> 44 at 5 deg/px) takes <= 4 channels.
            chunk = min(chunk, _CV_AREA_MAX_CHANNELS)
        thumbnails = []
        for start in range(0, len(square), chunk):
            stack = np.ascontiguousarray(np.moveaxis(square[start : start + chunk], 0, -1),
                                         dtype=np.float32)
            if scale != 1.0:
                stack *= scale
            thumbnails.append(np.moveaxis(self._filter_stack(stack, sigma_px), -1, 0))
        return np.concatenate(thumbnails)

    def _channel(self, frames: np.ndarray) -> np.ndarray:
        if self.config.channel == "gray":
            weights = np.array([0.299, 0.587, 0.114], dtype=np.float32)
            grey = frames.astype(np.float32) @ weights
            return grey / 255.0 if frames.dtype == np.uint8 else grey
        return frames[..., CHANNELS[self.config.channel]]

    def _filter_stack(self, stack: np.ndarray, sigma_px: float) -> np.ndarray:
        """Blur, downsample and Sobel an (H, W, n) stack; returns (R, R, n)."""
        n = stack.shape[-1]
        if sigma_px > 0:
            stack = cv2.GaussianBlur(stack, (0, 0), sigma_px)
        small = cv2.resize(stack, (self.resolution, self.resolution), interpolation=cv2.INTER_AREA)
        gx = cv2.Sobel(small, cv2.CV_32F, 1, 0, ksize=3)
        gy = cv2.Sobel(small, cv2.CV_32F, 0, 1, ksize=3)
        magnitude = cv2.magnitude(gx, gy)
        # cv2 drops a trailing channel axis of length 1; keep (R, R, n).
        return magnitude.reshape(self.resolution, self.resolution, n)

    def to_image(self, pn: np.ndarray) -> np.ndarray:
        """PN vector (n_pn,) back to an (R, R) float32 image, zero outside the mask (for plots)."""
        pn = np.asarray(pn, dtype=np.float32)
        if pn.shape != (self.n_pn,):
            raise ValueError(f"PN vector must have shape ({self.n_pn},); got {pn.shape}")
        image = np.zeros((self.resolution, self.resolution), dtype=np.float32)
        image[self.mask] = pn
        return image


def _ring_members(mask: np.ndarray) -> np.ndarray:
    """bool (n_rings, n_pn) one-hot: which ring (rounded radius) each masked pixel is on."""
    size = mask.shape[0]
    rows, cols = np.mgrid[:size, :size]
    centre = (size - 1) / 2.0
    ring = np.rint(np.hypot(rows - centre, cols - centre)).astype(int)[mask]
    _, index = np.unique(ring, return_inverse=True)
    return index[None, :] == np.arange(index.max() + 1)[:, None]


def _ring_zscore(pns: np.ndarray, rings: np.ndarray) -> np.ndarray:
    """Each ring of each PN vector (B, n_pn) to zero mean and unit standard deviation."""
    # float64, so a view gives the same float32 PNs alone or in any batch (BLAS blocking).
    pns = pns.astype(np.float64)
    rings = rings.astype(np.float64)
    counts = rings.sum(axis=1)
    mean = (pns @ rings.T) / counts
    centred = pns - mean @ rings
    sd = np.sqrt(((centred * centred) @ rings.T) / counts)
    inverse = np.divide(1.0, sd, out=np.zeros_like(sd), where=sd > 1e-6)
    return (centred * (inverse @ rings)).astype(np.float32)


def _rotation_matrix(dyaw_rad: float, center: tuple[float, float]) -> np.ndarray:
    # getRotationMatrix2D turns content counter-clockwise on screen for a positive angle; a left
    # turn (dyaw > 0) turns the content clockwise (module docstring), hence the minus sign.
    return cv2.getRotationMatrix2D(center, -math.degrees(dyaw_rad), 1.0)


def _image_center(image: np.ndarray) -> tuple[float, float]:
    h, w = image.shape[:2]
    return ((w - 1) / 2.0, (h - 1) / 2.0)


def rotate_yaw(
    image: np.ndarray, dyaw_rad: float, center: tuple[float, float] | None = None
) -> np.ndarray:
    """The view after the robot yaws by ``dyaw_rad`` (left positive), made by rotating the image.

    Works on frames (H, W[, C]) and on R x R thumbnails; ``center`` (cx, cy) is the zenith in
    pixel-centre coordinates, default the image centre. Bilinear interpolation; content rotated
    in from outside the image is zero.
    """
    image = np.asarray(image)
    if image.ndim not in (2, 3):
        raise ValueError(f"image must be (H, W) or (H, W, C); got shape {image.shape}")
    center = _image_center(image) if center is None else center
    h, w = image.shape[:2]
    return cv2.warpAffine(
        image,
        _rotation_matrix(dyaw_rad, center),
        (w, h),
        flags=cv2.INTER_LINEAR,
        borderMode=cv2.BORDER_CONSTANT,
        borderValue=0,
    )


def rotate_pn(optic_lobes: OpticLobes, pn: np.ndarray, dyaw_rad: float) -> np.ndarray:
    """A PN vector as if seen after a yaw of ``dyaw_rad``: to_image -> rotate_yaw -> mask."""
    return rotate_yaw(optic_lobes.to_image(pn), dyaw_rad)[optic_lobes.mask]


def yaw_rotations(image: np.ndarray, n_steps: int = 36) -> np.ndarray:
    """All ``n_steps`` yaw rotations (k * 360/n_steps degrees, k = 0..n-1) of an image.

    ``image`` is (H, W) or (H, W, C); returns (n_steps, *image.shape), rotation k being
    `rotate_yaw(image, 2*pi*k/n_steps)`. One OpenCV warp per rotation: measured faster than a
    single vectorised numpy gather over all rotations (0.3 ms vs 0.6 ms for 36 rotations of a
    32 x 32 thumbnail, 0.9 ms vs 11 ms for a 64 x 64 x 3 frame).
    """
    image = np.asarray(image)
    return np.stack([rotate_yaw(image, 2.0 * math.pi * k / n_steps) for k in range(n_steps)])
