"""Pinhole projection of the landing pad into the downward camera (the seed's vision module).

The seed extracted the pad's pixel x, y and radius from a 320x240 downward RGB image with a
hand-crafted vision module (SPEC §3). We compute the same three numbers geometrically, with no
rendering: project the pad centre through an ideal pinhole camera, and take the apparent radius
as ``f * R / depth`` (the radius of the projected disc seen face-on at the centre's depth).

Camera frame (OpenCV convention): x to the image right, y to the image bottom, z along the
optical axis. Mounted on the drone looking along body -z, with the top of the image towards the
nose: x_cam = -y_body, y_cam = -x_body, z_cam = -z_body.

Out-of-view rule: when the pad centre is behind the camera, or its projection falls outside the
image (u not in [0, width), v not in [0, height)), the three values are the sentinel
``PAD_NOT_VISIBLE = (-1, -1, 0)``; a radius of 0 therefore always means "pad not seen".
"""

from __future__ import annotations

import math
from dataclasses import dataclass

WIDTH = 320
HEIGHT = 240
HFOV_DEG = 90.0

PAD_NOT_VISIBLE = (-1.0, -1.0, 0.0)


@dataclass(frozen=True)
class Intrinsics:
    """Ideal pinhole intrinsics, square pixels, principal point at the image centre."""

    width: int = WIDTH
    height: int = HEIGHT
    hfov_deg: float = HFOV_DEG

    def __post_init__(self) -> None:
        if self.width <= 0 or self.height <= 0:
            raise ValueError("image size must be positive")
        if not 0.0 < self.hfov_deg < 180.0:
            raise ValueError("hfov_deg must be in (0, 180)")

    @property
    def focal(self) -> float:
        """Focal length in pixels."""
        return (self.width / 2.0) / math.tan(math.radians(self.hfov_deg) / 2.0)

    @property
    def fovy_deg(self) -> float:
        """Vertical field of view (what MuJoCo's camera ``fovy`` takes)."""
        return math.degrees(2.0 * math.atan((self.height / 2.0) / self.focal))


DEFAULT_INTRINSICS = Intrinsics()


def body_to_camera(px: float, py: float, pz: float):
    """Express a body-frame vector in the downward camera's frame."""
    return -py, -px, -pz


def project_pad(rel_body, pad_radius: float, intr: Intrinsics = DEFAULT_INTRINSICS):
    """Pixel x, pixel y and radius of the pad.

    Args:
        rel_body: pad centre minus camera position, expressed in the drone's body frame (3 floats).
        pad_radius: the pad disc's radius in metres.
        intr: camera intrinsics.

    Returns:
        ``(u, v, r)`` in pixels, or ``PAD_NOT_VISIBLE`` when out of view (see module doc).
    """
    xc, yc, zc = body_to_camera(*rel_body)
    if zc <= 1e-6:
        return PAD_NOT_VISIBLE
    f = intr.focal
    u = intr.width / 2.0 + f * xc / zc
    v = intr.height / 2.0 + f * yc / zc
    if not (0.0 <= u < intr.width and 0.0 <= v < intr.height):
        return PAD_NOT_VISIBLE
    return u, v, f * pad_radius / zc
