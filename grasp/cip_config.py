"""Parameters of the CIP stem-grasp detector (plant seed ``002_5fee67a01e17e683.txt`` §4.2).

:class:`CIPConfig` holds the seed's values for 640-px images; :func:`scale_parameters`
turns them into :class:`ScaledParameters` for the image a mask comes from (lengths scaled
by ``image_size / reference_size_px``, areas by its square, kernels rounded to odd sizes).
The detector itself is :func:`clutterkit.grasp.cip.detect_grasp`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

from clutterkit.errors import UserError


@dataclass
class CIPConfig:
    """Parameters of the CIP grasp detector; pixel sizes are for a 640-px image."""

    reference_size_px: int = field(default=640, metadata={"min": 1})
    """Image size (longer side, px) the pixel sizes below are set for (seed §4.2: 640 px,
    AdaptIS's input size)."""
    stem_width_range_px: tuple[float, float] = (2.0, 7.0)
    """Minimum and maximum stem width, px (seed §4.2: 2 to 7 px at 640 px). The proposal
    points lie on RoI contours, the first background pixels beside the stem, so the width
    filter keeps pairs whose distance minus ``2 × fingertip_margin_px`` is in this range."""
    min_roi_area_px: float = field(default=125.0, metadata={"min": 0.0})
    """Smallest RoI kept, px² (seed §4.2: 125 px at 640 px)."""
    cir_ratio: tuple[float, float] = (0.5, 0.9)
    """CIR size as a fraction of the upright box, (horizontal, vertical) (seed §3.4.3)."""
    finger_thickness_px: float = field(default=10.0, metadata={"min": 0.0})
    """Grasp rectangle height h, the finger thickness (the seed keeps it constant, §3.4,
    without a value; 10 px at 640 px is clutterkit's gripper)."""
    gripper_opening_px: float = field(default=20.0, metadata={"min": 0.0})
    """Fingertip distance of the open gripper, px: the width of the rectangle OGI counts the
    mask in (seed Eq. 3; the seed gives no value — 20 px at 640 px, about 3× the widest
    stem, is clutterkit's gripper)."""
    opening_kernel_px: int = field(default=3, metadata={"min": 1})
    """Preprocessing opening kernel (elliptic), px; 1 disables (seed §3.4.1 names the
    operation, not its size). It removes specks and any part thinner than the kernel, so
    3 px keeps stems of 3 px and more; set 1 for stems as thin as the seed's 2 px."""
    dilation_kernel_px: int = field(default=1, metadata={"min": 1})
    """Preprocessing dilation kernel, px; 1 disables. The seed dilates to fill small gaps of
    predicted masks (§3.4.1); a k-px dilation widens the stem by k - 1 px, which the
    rectangle's w then carries, so it is off by default for exact (GT) masks."""
    smoothing_kernel_px: int = field(default=5, metadata={"min": 1})
    """Median filter aperture that smooths the mask boundary, px; 1 disables (§3.4.1). A
    k-px median also removes lines thinner than about k / 2 px (5 px: under 3 px)."""
    roi_opening_kernel_px: int = field(default=3, metadata={"min": 1})
    """Opening kernel that separates touching RoIs, px; 1 disables (§3.4.1)."""
    contour_step: int = field(default=1, metadata={"min": 1})
    """Use every k-th contour point of a RoI as a proposal point (1 = all)."""
    refine_window_px: float = field(default=12.0, metadata={"min": 0.0})
    """How far along its contour the moved point may travel during refinement, px."""
    ogi_tolerance: float = field(default=0.05, metadata={"min": 0.0})
    """OGIs this close to the smallest count as equal (pixel noise of jagged edges) and go
    to the tie-break."""
    leaf_kernel_px: int = field(default=9, metadata={"min": 1})
    """Tie-break: an opening with a disk this wide removes the stem (and petioles) from the
    mask, leaving the leaves the clearance is measured to; must exceed the widest stem."""
    tie_break: Literal["stem", "clearance", "centre"] = field(
        default="stem", metadata={"choices": ("stem", "clearance", "centre")})
    """``stem``: only grasps centred on the main stem (the skeleton's longest path,
    :func:`clutterkit.grasp.cip_steps.main_stem`) compete, and among equal-OGI ones the
    most room wins — the largest distance to the nearest leaf or petiole pixel or end of
    the main stem — then the one nearest the CIR centre. ``clearance`` (before issue 28):
    any grasp, the largest distance to a leaf blade, then the CIR centre; ``centre``: the
    CIR centre only."""
    cir_centre: Literal["stem", "box"] = field(
        default="stem", metadata={"choices": ("stem", "box")})
    """Where the CIR is centred horizontally: on the main stem's axis (``stem``, the
    skeleton's longest path, :func:`clutterkit.grasp.cip_steps.main_stem`) or on the
    upright box (``box``). The seed centres it on the box because "the stems are almost in
    the middle of the bounding boxes" (§3.4.3); with the leaves on one side they are not."""
    fingertip_margin_px: float = field(default=0.5, metadata={"min": 0.0})
    """How far outside each stem edge the output fingertip points sit, px (not scaled):
    0.5 puts them on the centres of the first background pixels, where the seed's
    RoI-contour points lie and the plant generator puts its GT fingertips ("just outside
    the stem edges"). The rectangle's w includes it; OGI uses the stem width itself."""
    ogi_samples_per_px: int = field(default=2, metadata={"min": 1})
    """Sample density of the OGI integral (midpoint rule), samples per px and axis."""

    def check(self) -> None:
        """Cross-field checks; raises UserError naming the key."""
        lo, hi = self.stem_width_range_px
        if not 0 <= lo < hi:
            raise UserError(f"config key 'stem_width_range_px': need 0 <= min < max, got "
                            f"{list(self.stem_width_range_px)}")
        if not all(0 < r <= 1 for r in self.cir_ratio):
            raise UserError(f"config key 'cir_ratio': both ratios must lie in (0, 1], got "
                            f"{list(self.cir_ratio)}")
        for name in ("opening_kernel_px", "dilation_kernel_px", "smoothing_kernel_px",
                     "roi_opening_kernel_px", "contour_step", "ogi_samples_per_px",
                     "reference_size_px", "leaf_kernel_px"):
            if getattr(self, name) < 1:
                raise UserError(f"config key {name!r}: must be >= 1, got {getattr(self, name)}")
        if self.gripper_opening_px <= self.stem_width_range_px[1]:
            raise UserError("config key 'gripper_opening_px': must exceed the widest stem "
                            f"({self.stem_width_range_px[1]} px), got {self.gripper_opening_px}")
        if self.fingertip_margin_px < 0:
            raise UserError("config key 'fingertip_margin_px': must be >= 0, got "
                            f"{self.fingertip_margin_px}")
        if self.finger_thickness_px <= 0:
            raise UserError("config key 'finger_thickness_px': must be > 0, got "
                            f"{self.finger_thickness_px}")
        if self.leaf_kernel_px <= self.stem_width_range_px[1]:
            raise UserError("config key 'leaf_kernel_px': must exceed the widest stem "
                            f"({self.stem_width_range_px[1]} px), got {self.leaf_kernel_px}")


@dataclass(frozen=True)
class ScaledParameters:
    """:class:`CIPConfig` lengths at one image size (px, px², odd kernel sizes)."""

    stem_min: float
    stem_max: float
    min_roi_area: float
    finger_thickness: float
    gripper_opening: float
    opening_kernel: int
    dilation_kernel: int
    smoothing_kernel: int
    roi_opening_kernel: int
    leaf_kernel: int
    refine_window: int
    cir_ratio: tuple[float, float]


def _odd(k: float) -> int:
    """Nearest odd integer >= 1 (OpenCV median apertures must be odd)."""
    k = max(1, int(round(k)))
    return k if k % 2 else k + 1


def scale_parameters(config: CIPConfig, image_size: int) -> ScaledParameters:
    """The config's pixel sizes for an image whose longer side is ``image_size`` px."""
    s = float(image_size) / float(config.reference_size_px)

    def kernel(k: int) -> int:
        return 1 if k <= 1 else _odd(k * s)

    lo, hi = config.stem_width_range_px
    return ScaledParameters(
        stem_min=lo * s, stem_max=hi * s, min_roi_area=config.min_roi_area_px * s * s,
        finger_thickness=config.finger_thickness_px * s,
        gripper_opening=config.gripper_opening_px * s,
        opening_kernel=kernel(config.opening_kernel_px),
        dilation_kernel=kernel(config.dilation_kernel_px),
        smoothing_kernel=kernel(config.smoothing_kernel_px),
        roi_opening_kernel=kernel(config.roi_opening_kernel_px),
        leaf_kernel=kernel(config.leaf_kernel_px),
        refine_window=max(1, int(math.ceil(config.refine_window_px * s))),
        cir_ratio=tuple(config.cir_ratio))
