"""The lens and the rectification: how a real rectified pair is made from two distorted raw images.

KITTI's rectified images are not what a pinhole camera records. Each camera's lens bends the rays
(OpenCV's model: radial k1, k2, k3 and tangential p1, p2) onto a raw sensor whose focal length is
larger than the rectified one (2011_09_26: 984 px against 721.5), and the rectification resamples
the raw image bilinearly through ``cv2.initUndistortRectifyMap(K_raw, D, R_rect, P_rect)``. So the
rectified image is the raw one shrunk by 0.73 at its centre and about 1:1 at its borders (where the
barrel distortion has squeezed the raw image), the noise and the fixed pattern are the raw sensor's,
interpolated, and each camera's raw optical axis sits where its own ``R_rect`` puts it (the right
camera's 23 mrad to the side of the rectified one on 2011_09_26).

The testbench renders the rectified (pinhole) image; ``LensRig`` makes the raw image from it
(each raw pixel samples the rendered image where the lens sends its ray: the inverse map, by
OpenCV's iterative undistortion) and rectifies it back with the forward map, as the real chain
does. With a perfect calibration the two maps are each other's inverse (to 0.01 px, tested), so
the geometry of the rectified pair is unchanged: what changes is its sharpness, its noise and where
both vary over the image. Written here because no library synthesises a distorted image from a
pinhole one (OpenCV goes the other way only).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import cv2
import numpy as np
from scipy.spatial.transform import Rotation

from sim.rig import RigSpec

#: pixels of raw image kept around the part the rectification reads (bilinear reads one beyond)
MARGIN_PX = 2


@dataclass(frozen=True)
class Lens:
    """One camera's lens and raw sensor, relative to the rectified camera ``rig`` describes."""

    focal_ratio: float  # raw focal length / rectified focal length
    distortion: tuple[float, float, float, float, float]  # OpenCV's (k1, k2, p1, p2, k3), raw normalised coordinates
    rotation_mrad: tuple[float, float, float]  # R_rect (raw -> rectified camera) as a rotation vector

    @property
    def R_rect(self) -> np.ndarray:
        return Rotation.from_rotvec(np.asarray(self.rotation_mrad) * 1e-3).as_matrix()


def _raw_K(rig: RigSpec, lens: Lens, offset: tuple[float, float] = (0.0, 0.0)) -> np.ndarray:
    f = lens.focal_ratio
    return np.array([[f * rig.fx, 0.0, offset[0]], [0.0, f * rig.fy, offset[1]], [0.0, 0.0, 1.0]])


def rectification_map(rig: RigSpec, lens: Lens, K_raw: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Raw-image coordinates of each rectified pixel (what the real rectification reads)."""
    return cv2.initUndistortRectifyMap(K_raw, np.asarray(lens.distortion), lens.R_rect, rig.K, (rig.width, rig.height), cv2.CV_32FC1)


def raw_map(rig: RigSpec, lens: Lens, K_raw: np.ndarray, raw_size: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    """Rectified-image coordinates of each raw pixel (where its ray meets the rendered image)."""
    w, h = raw_size
    u, v = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
    pts = np.stack([u.ravel(), v.ravel()], axis=-1).reshape(-1, 1, 2)
    crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 50, 1e-9)
    D = np.asarray(lens.distortion)
    if hasattr(cv2, "undistortPointsIter"):  # OpenCV 4: the iterating form has its own name
        q = cv2.undistortPointsIter(pts, K_raw, D, lens.R_rect, rig.K, crit)
    else:  # OpenCV 5: undistortPoints takes the criteria (its default is 5 iterations, too few at the borders)
        q = cv2.undistortPoints(pts, K_raw, D, R=lens.R_rect, P=rig.K, criteria=crit)
    q = q.reshape(h, w, 2)
    return q[..., 0].astype(np.float32), q[..., 1].astype(np.float32)


class LensRig:
    """Both cameras' raw sensors of a rectified ``rig``: one raw size for the two (the larger
    bounding box of what the rectification reads, plus ``MARGIN_PX``), each camera's principal point
    placed so that its part fits."""

    def __init__(self, rig: RigSpec, lenses: tuple[Lens, Lens], calibrated: tuple[Lens, Lens] | None = None):
        """``calibrated``: the lenses the rectification believes in (default: the true ``lenses``); where
        they differ, the rectified pair carries the calibration's residual distortion."""
        self.rig, self.lenses = rig, lenses
        self.calibrated = calibrated or lenses
        boxes = []
        for lens in lenses:
            mx, my = rectification_map(rig, lens, _raw_K(rig, lens))
            boxes.append((float(mx.min()), float(my.min()), float(mx.max()), float(my.max())))
        w = int(np.ceil(max(b[2] - b[0] for b in boxes))) + 2 * MARGIN_PX + 1
        h = int(np.ceil(max(b[3] - b[1] for b in boxes))) + 2 * MARGIN_PX + 1
        self.raw_size = (w, h)
        self.K_raw = [_raw_K(rig, lens, (MARGIN_PX - np.floor(b[0]), MARGIN_PX - np.floor(b[1]))) for lens, b in zip(lenses, boxes)]
        self.to_raw = [raw_map(rig, lens, K, self.raw_size) for lens, K in zip(lenses, self.K_raw)]
        self.to_rect = [rectification_map(rig, lens, K) for lens, K in zip(self.calibrated, self.K_raw)]
        for cam in (0, 1):
            self._check_inverse(cam)

    def _check_inverse(self, cam: int) -> None:
        """The lens's model must invert over the whole image (a polynomial distortion folds back beyond
        the field it was calibrated on: KITTI's 2011_09_26 lens at 1384x1032 is 20 px off in the corners)."""
        true = self.lenses[cam]  # the true lens's forward map: a calibration error is not a failure to invert
        mx, my = self.to_rect[cam] if self.calibrated[cam] == true else rectification_map(self.rig, true, self.K_raw[cam])
        back_u = cv2.remap(self.to_raw[cam][0], mx, my, cv2.INTER_LINEAR)
        back_v = cv2.remap(self.to_raw[cam][1], mx, my, cv2.INTER_LINEAR)
        u, v = np.meshgrid(np.arange(self.rig.width, dtype=np.float32), np.arange(self.rig.height, dtype=np.float32))
        err = np.hypot(back_u - u, back_v - v)
        if err.max() > 0.05:
            i = np.unravel_index(int(np.argmax(err)), err.shape)
            raise ValueError(f"camera {cam}'s lens (distortion {list(self.lenses[cam].distortion)}) does not invert over the "
                             f"{self.rig.width}x{self.rig.height} image at fx {self.rig.fx:g}: a round trip through the raw image is "
                             f"{err.max():.2f} px off at pixel ({i[1]}, {i[0]}); a lens belongs to the geometry it was calibrated for")

    def raw_rig(self, camera: int) -> RigSpec:
        """The raw sensor as a rig (its size, focal length and principal point): where the vignetting
        and the fixed pattern live."""
        K = self.K_raw[camera]
        return replace(self.rig, width=self.raw_size[0], height=self.raw_size[1], fx=float(K[0, 0]), principal_point=(float(K[0, 2]), float(K[1, 2])))

    def raw_image(self, img: np.ndarray, camera: int) -> np.ndarray:
        """The raw image the lens makes of the rendered (rectified) ``img``."""
        return cv2.remap(img, *self.to_raw[camera], cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)

    def rectify(self, raw: np.ndarray, camera: int) -> np.ndarray:
        """The rectified image of a raw one (bilinear, as the real rectification)."""
        return cv2.remap(raw, *self.to_rect[camera], cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
