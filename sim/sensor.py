"""The realism profile: what a real camera pair does to the rendered images, one small effect each.

The renderer gives a noise-free, sharp, perfectly calibrated pair. ``SensorPipeline`` turns it into
what a KITTI-like camera records, in the physical order of the effects (each a function below,
switched off by its strength 0, and named in ``EFFECTS``):

1. calibration the estimator does not know (right image only): a small rotation of the right camera,
   a focal-length error and a residual vertical disparity, as one homography, and the rectification's
   residual vertical disparity that grows towards the image's corners (``vertical_disparity_xy_px``);
2. exposure-time motion blur from the camera's rotation rate during the exposure;
   then, with a lens (``lens_focal_ratio`` not 0; sim/lens.py), the raw image the distorting lens makes on
   its larger sensor: the effects 3-6 act on that raw image, and the 8-bit result is rectified back
   bilinearly, as KITTI's rectified images were made (so they are softer at the borders than at the
   centre and their noise is interpolated); ``lens_k1_error`` makes the rectification's k1 differ from
   the lens's, a residual distortion of the calibration;
3. optics: defocus / lens softness (a Gaussian PSF) and vignetting (cos^4-like fall-off);
4. exposure: auto-exposure following the scene's brightness with a lag, a left/right gain mismatch;
5. sensor: fixed-pattern noise (per-pixel gain and offset), shot and read noise;
6. a tone curve (gamma), saturation at full scale and 8-bit quantisation;
7. time stamps: the images' time stamps jitter about the capture times (``timestamp_jitter_s``; the
   OXTS stamps stay true), as the real extracts' image stamps do;
8. scene, applied by the renderer (``scene_options`` -> sim.scene.SceneOptions): cast shadows of a
   low sun and harder light (stronger sun, weaker ambient).

A baseline error (the true baseline differs from the written one) is done by the renderer: the
cameras are placed ``baseline_error`` apart more than the calibration files say (``render_rig``).
So is pixel integration (``supersample``): a sensor's pixel collects the light over its area, where
the renderer samples its centre, so polygon edges and texture steps fall on whole pixels and the
tracker's sub-pixel positions lock onto them (results/kitti/peak_locking.md); the renderer then draws
``supersample`` times the image size and each block of pixels is averaged (``render_size_rig``,
``integrate_pixels``) before the effects above.

Profiles: ``clean`` (nothing: the world as it was, byte for byte) and ``kitti``, whose strengths come
from the real extracts' statistics (``python -m bench.fidelity``; the figure each was set from is in
the comment beside it). A scenario's ``[realism]`` table names a profile and may override any
strength; unknown keys are errors naming the key. Everything is deterministic for a given seed:
the fixed pattern from (seed, camera), the noise of frame k from (seed, k). The auto-exposure's state
(a gain) is written beside each frame (``sensor/NNNNNNNNNN.txt``) so that a resumed drive continues
it exactly.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields, replace
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from sim.lens import Lens, LensRig
from sim.rig import RigSpec


@dataclass(frozen=True)
class Realism:
    """Strengths of the effects; 0 (or 1 for the ratios) switches an effect off."""

    profile: str = "clean"
    # calibration error unknown to the estimator (right camera)
    right_rotation_mrad: tuple[float, float, float] = (0.0, 0.0, 0.0)  # about camera x, y, z
    focal_error: float = 0.0  # relative focal error of the right camera
    vertical_disparity_px: float = 0.0  # right row - left row of the same point
    # right row - left row that grows as x y (x, y: normalised image coordinates, (u - u0) / fx, (v - v0) / fy):
    # the real rectified pairs' field, opposite signs in the two diagonals of the image
    vertical_disparity_xy_px: float = 0.0
    baseline_error: float = 0.0  # relative: true baseline = written baseline * (1 + error)
    # exposure-time motion blur
    exposure_s: float = 0.0
    # time stamps: the images' stamps differ from the capture times by white noise of this spread (s)
    timestamp_jitter_s: float = 0.0
    # optics
    defocus_sigma_px: float = 0.0
    vignetting: float = 0.0  # relative loss of light in the image corners
    # exposure
    auto_exposure_target: float = 0.0  # grey level the auto-exposure aims the image mean at (0: off)
    auto_exposure_lag_frames: float = 0.0  # time constant of its response
    auto_exposure_max_gain: float = 4.0
    gain_mismatch: float = 0.0  # right gain / left gain - 1
    # sensor
    prnu: float = 0.0  # per-pixel relative gain spread (photo-response non-uniformity)
    dsnu: float = 0.0  # per-pixel offset spread (grey levels)
    shot_noise: float = 0.0  # variance per grey level of signal (grey levels)
    read_noise: float = 0.0  # grey levels
    # tone
    gamma: float = 1.0  # output = 255 (input / 255) ** (1 / gamma)
    contrast: float = 1.0  # scales deviations from mid-grey before the tone curve
    black_level: float = 0.0  # grey levels added before the tone curve
    # scene (applied by the renderer: sim.scene.SceneOptions)
    shadows: bool = False  # cast shadows of the sun
    shadow_map_size: float = 1024.0  # texels of the shadow map (its cost: two passes a pair, whatever the image size)
    sun_elevation_deg: float = 0.0  # 0: the scene's default sun (about 55 degrees high)
    sun_azimuth_deg: float = 0.0  # compass direction the sun stands in (0 north, 90 east)
    sun_diffuse: float = 0.0  # 0: the scene's default (0.62)
    ambient: float = 0.0  # 0: the scene's default (0.38)
    # pixel integration: render at this whole multiple of the image size, average each block (1: off)
    supersample: float = 1.0
    # lens and rectification (sim/lens.py; focal ratio 0: off): each camera records a distorted raw image on a
    # sensor of focal length lens_focal_ratio x fx through its lens (OpenCV's k1, k2, p1, p2, k3) turned by its
    # rectifying rotation (R_rect as a rotation vector), and the rectified image is resampled from it bilinearly;
    # the sensor's effects (defocus, vignetting, fixed pattern, noise, tone) then act on the raw image
    lens_focal_ratio: tuple[float, float] = (0.0, 0.0)  # left, right
    lens_distortion_left: tuple[float, float, float, float, float] = (0.0, 0.0, 0.0, 0.0, 0.0)
    lens_distortion_right: tuple[float, float, float, float, float] = (0.0, 0.0, 0.0, 0.0, 0.0)
    lens_rotation_left_mrad: tuple[float, float, float] = (0.0, 0.0, 0.0)
    lens_rotation_right_mrad: tuple[float, float, float] = (0.0, 0.0, 0.0)
    # the rectification's k1 minus the lens's (left, right): a calibration error that leaves a residual distortion
    lens_k1_error: tuple[float, float] = (0.0, 0.0)

    @property
    def has_lens(self) -> bool:
        return any(self.lens_focal_ratio)

    @property
    def is_clean(self) -> bool:
        return self.without_name() == Realism().without_name()

    def without_name(self) -> Realism:
        return replace(self, profile="clean")


PROFILES: dict[str, Realism] = {
    "clean": Realism(),
    # KITTI-like; each figure from the real extracts as bench.fidelity measured them (results/fidelity.md)
    "kitti": Realism(
        # Calibrated on raw 2011_09_26_drive_0039 (the residential drive the paper is about), checked on
        # raw 0005 and odometry 00; the figures are bench.fidelity's and bench.vo_bias's on the real frames.
        profile="kitti",
        # right - left rows of the real stereo matches fitted as a + b x + c y + e x y (x, y normalised image
        # coordinates; results/kitti/independent_front_end.md): on 0039 a = -0.38 px, b = -0.02 px (0005: -0.30,
        # +0.06; odometry 00: -0.18, -0.18). A roll of the right camera by rz makes b = fx rz; a is the vertical
        # shift. (Set from the mean and the slope along u alone, before the e x y field below was measured, they
        # were -0.35 px and -0.16 mrad: the field's x y, over more points below the centre than above, had
        # passed for a roll.)
        right_rotation_mrad=(0.0, 0.0, -0.03),
        vertical_disparity_px=-0.38,
        # the stereo matches' right - left rows fitted as a + b x + c y + e x y (bench.fidelity's row): e = +5.7 px
        # on 0039 (0005: +6.1; odometry 00, another day's calibration: +6.2), alike for near and far points and for
        # SIFT keypoints matched in each image on their own (results/kitti/independent_front_end.md): the
        # rectification's, about 1 px at the corners; its horizontal counterpart is not measured (the depths' own
        # errors hide it), so none is set
        vertical_disparity_xy_px=5.7,
        # the right image's relative magnification: VO's yaw-rate bias on raw 0005 calls for 6.6e-4 (results/kitti/
        # right_scale.md; results/fidelity_magnified.md with it), the images' own two-view fit for about 2e-4, and
        # 0039's yaw does not answer it: no one figure, so none is set
        focal_error=0.0,
        baseline_error=0.0,  # likewise (it would scale VO's speed; the real speed bias has no consistent sign)
        exposure_s=0.002,  # KITTI's daylight shutter is short (about 2 ms); rotation blur stays under a pixel
        timestamp_jitter_s=0.0007,  # real image stamps' interval spread 1.0 ms (0005: 0.92, 0039: 1.00 ms): 0.7 ms a stamp
        defocus_sigma_px=0.65,  # high-frequency power share (> 0.25 cycles/px) of the real frames: 9.3e-4 on 0039
        vignetting=0.2,  # no direct figure (the real grey mean over the image is what is matched)
        auto_exposure_target=125.0,  # grey mean of the real frames: 119 on 0039 (after the contrast below)
        auto_exposure_lag_frames=3.0,  # no figure: the extracts hold no sudden change of light to read the lag from
        gain_mismatch=0.02,  # no figure measured here (a typical spread between two sensors of one type)
        prnu=0.003,  # fixed pattern: typical CCD figures (below the noise estimate's resolution here)
        dsnu=0.2,
        shot_noise=0.0048,  # with read_noise: the high-pass noise estimate (bench.fidelity.noise_sigma) of the real frames, 0.66 on 0039
        read_noise=0.3,
        gamma=1.0,
        contrast=1.2,  # grey spread 84 and saturated share 0.15 of the real frames (burnt-out sky, white walls)
        black_level=0.0,
        # a low sun with hard light: deep cast shadows (KITTI's drives are sunny, shadows cross the road)
        shadows=True,
        sun_elevation_deg=30.0,
        sun_azimuth_deg=200.0,
        sun_diffuse=0.8,
        ambient=0.3,  # shadows about half as bright as sunlit ground; deeper ones take the road's corners (fraction below the horizon)
    ),
}
FIELDS = {f.name for f in fields(Realism)}


def realism_from(table: dict[str, Any]) -> Realism:
    """A profile by name with its overrides, e.g. ``{"profile": "kitti", "read_noise": 2.0}``."""
    name = table.get("profile", "clean")
    if name not in PROFILES:
        raise ValueError(f"[realism] profile = {name!r} is not a profile (known: {sorted(PROFILES)})")
    base = PROFILES[name]
    over = {}
    for key, value in table.items():
        if key == "profile":
            continue
        if key not in FIELDS:
            raise ValueError(f"[realism] has an unknown key {key!r} (allowed: {sorted(FIELDS)})")
        default = getattr(base, key)
        if isinstance(default, bool):
            if not isinstance(value, bool):
                raise ValueError(f"[realism] {key} must be true or false, got {value!r}")
        elif isinstance(default, tuple):
            if not (isinstance(value, (list, tuple)) and len(value) == len(default)):
                raise ValueError(f"[realism] {key} must be a list of {len(default)} numbers, got {value!r}")
            value = tuple(_number(key, x) for x in value)
        else:
            value = _number(key, value)
        over[key] = value
    r = replace(base, **over)
    _check_ranges(r)
    return r


def _number(key: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ValueError(f"[realism] {key} must be a number, got {value!r}")
    return float(value)


def _check_ranges(r: Realism) -> None:
    limits = {"shadow_map_size": (128, 8192), "sun_elevation_deg": (0, 90), "sun_azimuth_deg": (-360, 360), "sun_diffuse": (0, 1.5), "ambient": (0, 1),
              "exposure_s": (0, 0.05), "timestamp_jitter_s": (0, 0.01), "defocus_sigma_px": (0, 5), "vignetting": (0, 0.9), "auto_exposure_target": (0, 250),
              "auto_exposure_lag_frames": (0, 100), "auto_exposure_max_gain": (1, 16), "gain_mismatch": (-0.5, 0.5),
              "prnu": (0, 0.2), "dsnu": (0, 20), "shot_noise": (0, 5), "read_noise": (0, 30), "gamma": (0.3, 3),
              "contrast": (0.2, 3), "black_level": (-50, 50), "focal_error": (-0.05, 0.05), "vertical_disparity_px": (-5, 5), "vertical_disparity_xy_px": (-20, 20),
              "baseline_error": (-0.2, 0.2), "supersample": (1, 4)}  # fmt: skip
    for key, (lo, hi) in limits.items():
        v = getattr(r, key)
        if not lo <= v <= hi:
            raise ValueError(f"[realism] {key} = {v} is outside [{lo}, {hi}]")
    if r.supersample != int(r.supersample):
        raise ValueError(f"[realism] supersample = {r.supersample} must be a whole number (1 to 4)")
    if any(abs(x) > 20 for x in r.right_rotation_mrad):
        raise ValueError(f"[realism] right_rotation_mrad = {r.right_rotation_mrad}: each within 20 mrad")
    if r.has_lens:
        if not all(0.5 <= f <= 3.0 for f in r.lens_focal_ratio):
            raise ValueError(f"[realism] lens_focal_ratio = {list(r.lens_focal_ratio)}: each within [0.5, 3] (or both 0: no lens)")
        for key in ("lens_distortion_left", "lens_distortion_right"):
            if any(abs(x) > 2.0 for x in getattr(r, key)):
                raise ValueError(f"[realism] {key} = {list(getattr(r, key))}: each coefficient within [-2, 2]")
        if any(abs(x) > 0.1 for x in r.lens_k1_error):
            raise ValueError(f"[realism] lens_k1_error = {list(r.lens_k1_error)}: each within [-0.1, 0.1]")
        for key in ("lens_rotation_left_mrad", "lens_rotation_right_mrad"):
            if any(abs(x) > 100.0 for x in getattr(r, key)):
                raise ValueError(f"[realism] {key} = {list(getattr(r, key))}: each within 100 mrad")


def check_realism_table(table: dict[str, Any]) -> dict[str, Any]:
    """The scenario's [realism] table as it is kept in the scenario (checked, profile name first)."""
    realism_from(table)
    return {"profile": table.get("profile", "clean"), **{k: v for k, v in table.items() if k != "profile"}}


def scene_options(r: Realism) -> dict[str, Any]:
    """The profile's keyword arguments of sim.scene.SceneOptions (none for the clean profile)."""
    out: dict[str, Any] = {}
    if r.shadows:
        out["shadows"] = True
        out["shadow_size"] = int(r.shadow_map_size)
    if r.sun_elevation_deg > 0.0:
        el, az = math.radians(r.sun_elevation_deg), math.radians(r.sun_azimuth_deg)
        toward_sun = (math.cos(el) * math.sin(az), math.cos(el) * math.cos(az), math.sin(el))  # east, north, up
        out["sun_dir"] = tuple(-x for x in toward_sun)
    if r.sun_diffuse > 0.0:
        out["sun_diffuse"] = r.sun_diffuse
    if r.ambient > 0.0:
        out["ambient"] = r.ambient
    return out


def render_rig(rig: RigSpec, r: Realism) -> RigSpec:
    """The rig the renderer places: the true baseline (``baseline_error``), the written one unchanged."""
    return rig if r.baseline_error == 0.0 else replace(rig, baseline=rig.baseline * (1.0 + r.baseline_error))


def render_size_rig(rig: RigSpec, r: Realism) -> RigSpec:
    """The rig at ``supersample`` times its size: pixel (u, v) of the image is the block whose
    centre is s (u + 1/2) - 1/2 in the large one, so the principal point maps alike."""
    s = int(r.supersample)
    if s == 1:
        return rig
    return replace(rig, width=rig.width * s, height=rig.height * s, fx=rig.fx * s,
                   principal_point=((rig.u0 + 0.5) * s - 0.5, (rig.v0 + 0.5) * s - 0.5))  # fmt: skip


def integrate_pixels(img: np.ndarray, rig: RigSpec) -> np.ndarray:
    """Each block of a supersampled image averaged into one pixel of ``rig``'s size (an exact box
    mean for a whole factor: OpenCV's area interpolation)."""
    if img.shape[:2] == (rig.height, rig.width):
        return img
    return cv2.resize(img, (rig.width, rig.height), interpolation=cv2.INTER_AREA)


# ---- the effects, each a small function -------------------------------------------------------
def calibration_homography(rig: RigSpec, r: Realism) -> np.ndarray | None:
    """Right image: H = T(dv) K' R K^-1 (pixels of the perfect right camera -> the miscalibrated one).
    R: the right camera's unknown rotation; K': its focal length off by ``focal_error``; T(dv): the
    residual vertical disparity (right rows move by dv)."""
    if not any(r.right_rotation_mrad) and r.focal_error == 0.0 and r.vertical_disparity_px == 0.0:
        return None
    from scipy.spatial.transform import Rotation

    K = rig.K
    Kp = K.copy()
    Kp[0, 0] *= 1.0 + r.focal_error
    Kp[1, 1] *= 1.0 + r.focal_error
    R = Rotation.from_rotvec(np.asarray(r.right_rotation_mrad) * 1e-3).as_matrix()
    T = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, r.vertical_disparity_px], [0.0, 0.0, 1.0]])
    return T @ Kp @ R @ np.linalg.inv(K)


def saddle_maps(rig: RigSpec, H: np.ndarray | None, e_xy: float) -> tuple[np.ndarray, np.ndarray]:
    """cv2.remap's maps of the right image: the homography H's image (``calibration_homography``,
    or none), whose rows then move down by e_xy x y (x, y the normalised coordinates of the output
    pixel): out(q) = perfect(H^-1 (q - (0, e_xy x y)))."""
    u, v = np.meshgrid(np.arange(rig.width, dtype=np.float64), np.arange(rig.height, dtype=np.float64))
    x, y = (u - rig.u0) / rig.fx, (v - rig.v0) / rig.fy
    q = np.stack([u, v - e_xy * x * y, np.ones_like(u)], axis=-1)
    p = q @ np.linalg.inv(H).T if H is not None else q
    return (p[..., 0] / p[..., 2]).astype(np.float32), (p[..., 1] / p[..., 2]).astype(np.float32)


def warp_right(img: np.ndarray, H: np.ndarray | None, maps: tuple[np.ndarray, np.ndarray] | None = None) -> np.ndarray:
    """The right image through ``maps`` (:func:`saddle_maps`) where given, else the homography H alone."""
    if maps is not None:
        return cv2.remap(img, *maps, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    if H is None:
        return img
    return cv2.warpPerspective(img, H, (img.shape[1], img.shape[0]), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)


def motion_blur(img: np.ndarray, rig: RigSpec, omega_cam: np.ndarray | None, exposure_s: float) -> np.ndarray:
    """Blur along the image motion a rotation rate ``omega_cam`` (camera axes, rad/s) makes during the
    exposure: (du, dv) = fx (omega_y, -omega_x) t (rotation moves the whole image alike; the radial flow
    of forward motion is left out). Below half a pixel nothing is done."""
    if exposure_s <= 0.0 or omega_cam is None:
        return img
    du, dv = rig.fx * omega_cam[1] * exposure_s, -rig.fy * omega_cam[0] * exposure_s
    length = math.hypot(du, dv)
    if length < 0.5:
        return img
    n = int(math.ceil(length)) * 2 + 1
    k = np.zeros((n, n), np.float32)
    c = n // 2
    for s in np.linspace(-0.5, 0.5, 4 * n):
        k[int(round(c + s * dv)), int(round(c + s * du))] += 1.0
    return cv2.filter2D(img, -1, k / k.sum(), borderType=cv2.BORDER_REPLICATE)


def defocus(img: np.ndarray, sigma_px: float) -> np.ndarray:
    """A Gaussian point-spread function; its kernel is cut at the whole pixel within 3 sigma (OpenCV's own choice, 4 sigma, costs
    twice as much at the small sigmas used here and changes the image by under 0.2 %)."""
    if sigma_px <= 0.0:
        return img
    k = 2 * max(1, int(3.0 * sigma_px)) + 1
    return cv2.GaussianBlur(img, (k, k), sigma_px, borderType=cv2.BORDER_REPLICATE)


def vignetting_map(rig: RigSpec, strength: float) -> np.ndarray:
    """Relative illumination 1 - strength r^4 / r_corner^4 (a cos^4-like fall-off, r from the principal point)."""
    v, u = np.mgrid[0 : rig.height, 0 : rig.width].astype(np.float32)
    r2 = (u - rig.u0) ** 2 + (v - rig.v0) ** 2
    r2c = max((x - rig.u0) ** 2 + (y - rig.v0) ** 2 for x in (0, rig.width - 1) for y in (0, rig.height - 1))
    return (1.0 - strength * (r2 / r2c) ** 2).astype(np.float32)


def fixed_pattern(rig: RigSpec, r: Realism, seed: int, camera: int) -> tuple[np.ndarray, np.ndarray]:
    """Per-pixel gain (1 + prnu N(0,1)) and offset (dsnu N(0,1)) of one camera, fixed for the seed."""
    rng = np.random.default_rng([seed, camera, 11])
    shape = (rig.height, rig.width)
    gain = 1.0 + r.prnu * rng.standard_normal(shape, dtype=np.float32) if r.prnu > 0 else np.ones(shape, np.float32)
    offset = r.dsnu * rng.standard_normal(shape, dtype=np.float32) if r.dsnu > 0 else None
    return gain.astype(np.float32), offset


def unit_normal(shape: tuple[int, int], seed: int) -> np.ndarray:
    """Standard normal samples of a seed: OpenCV's generator (cv2.randn), five times faster than numpy's
    here (7 against 40 ms for a 1384x1032 image); cv2.setRNGSeed is the calling thread's generator."""
    cv2.setRNGSeed(int(seed))
    out = np.empty(shape, np.float32)
    cv2.randn(out, 0.0, 1.0)
    return out


def sensor_noise(x: np.ndarray, r: Realism, normal: np.ndarray) -> np.ndarray:
    """Shot noise (variance ``shot_noise`` per grey level of signal) and read noise; ``normal``: unit
    normal samples of the image's shape."""
    if r.shot_noise <= 0.0 and r.read_noise <= 0.0:
        return x
    sigma = cv2.sqrt(cv2.addWeighted(x, r.shot_noise, x, 0.0, r.read_noise**2))  # x >= 0 here: light and gains are
    return cv2.add(x, cv2.multiply(normal, sigma))


def tone_and_quantise(x: np.ndarray, r: Realism) -> np.ndarray:
    """Contrast about mid-grey, black level, gamma, saturation at 255 and rounding to 8 bits (OpenCV's
    saturate_cast rounds to nearest and clips in the same pass)."""
    beta = 127.5 * (1.0 - r.contrast) + r.black_level
    if r.gamma == 1.0:
        return cv2.addWeighted(x, r.contrast, x, 0.0, beta, dtype=cv2.CV_8U)
    x = np.clip(cv2.addWeighted(x, r.contrast, x, 0.0, beta), 0.0, 255.0)
    return cv2.addWeighted(cv2.pow(x * (1.0 / 255.0), 1.0 / r.gamma), 255.0, x, 0.0, 0.0, dtype=cv2.CV_8U)


def lens_rig(rig: RigSpec, r: Realism) -> LensRig | None:
    """The two cameras' lenses and raw sensors (sim/lens.py), or None without a lens stage."""
    if not r.has_lens:
        return None
    true = (Lens(r.lens_focal_ratio[0], r.lens_distortion_left, r.lens_rotation_left_mrad),
            Lens(r.lens_focal_ratio[1], r.lens_distortion_right, r.lens_rotation_right_mrad))  # fmt: skip
    if not any(r.lens_k1_error):
        return LensRig(rig, true)
    cal = tuple(replace(lens, distortion=(lens.distortion[0] + dk1, *lens.distortion[1:])) for lens, dk1 in zip(true, r.lens_k1_error))
    return LensRig(rig, true, cal)


def metered_brightness(img: np.ndarray) -> float:
    """Mean grey level of every 8th pixel of every 8th row (what the auto-exposure meters on)."""
    return float(img[::8, ::8].mean())


class SensorPipeline:
    """Applies a ``Realism`` to each rendered pair; ``state_dir`` keeps the auto-exposure state per frame."""

    def __init__(self, r: Realism, rig: RigSpec, seed: int, state_dir: Path | None = None):
        self.r, self.rig, self.seed = r, rig, int(seed)
        self.state_dir = state_dir
        self.H = calibration_homography(rig, r)
        self.maps = saddle_maps(rig, self.H, r.vertical_disparity_xy_px) if r.vertical_disparity_xy_px != 0.0 else None
        self.lens = lens_rig(rig, r)
        # the sensor's own geometry: the raw image's where there is a lens stage, else the rectified one
        self.sensor_rigs = [self.lens.raw_rig(cam) for cam in (0, 1)] if self.lens is not None else [rig, rig]
        self.gain_map, self.offset = [], []
        for cam, srig in enumerate(self.sensor_rigs):
            vig = vignetting_map(srig, r.vignetting) if r.vignetting > 0 else None
            g, o = fixed_pattern(srig, r, seed, cam)
            self.gain_map.append(g * vig if vig is not None else g)
            self.offset.append(o)
        self.ae_gain = 1.0
        self.last_k = -1
        self.clean = r.is_clean
        self.jitter = r.timestamp_jitter_s > 0.0

    def time_stamp_error(self, k: int) -> float:
        """Seconds the image time stamp of frame k is off the capture time (deterministic per frame)."""
        return float(self.r.timestamp_jitter_s * np.random.default_rng([self.seed, k, 9]).standard_normal())

    # ---- auto-exposure state (resumable) ------------------------------------------------------
    def _state_path(self, k: int) -> Path | None:
        return None if self.state_dir is None else self.state_dir / f"{k:010d}.txt"

    def _restore(self, k: int) -> None:
        """Before frame k: the gain after frame k-1 (from its file when the frames before were not run here)."""
        if self.r.auto_exposure_target <= 0.0:
            return
        if k == 0:
            self.ae_gain = 1.0
        elif self.last_k != k - 1:
            p = self._state_path(k - 1)
            if p is None or not p.is_file():
                raise FileNotFoundError(f"auto-exposure state of frame {k - 1} ({p}) is missing: the drive cannot be resumed at frame {k}")
            self.ae_gain = float(p.read_text().split()[0])

    def _save(self, k: int) -> None:
        p = self._state_path(k)
        if p is not None and self.r.auto_exposure_target > 0.0:
            p.parent.mkdir(parents=True, exist_ok=True)
            tmp = p.with_name(f".{p.name}.tmp")
            tmp.write_text(f"{self.ae_gain:.17g}\n")
            tmp.replace(p)

    def _auto_exposure(self, radiance_mean: float) -> None:
        """After a frame: the gain moves towards target / scene brightness with time constant ``lag``."""
        r = self.r
        if r.auto_exposure_target <= 0.0:
            return
        want = min(r.auto_exposure_max_gain, max(1.0 / r.auto_exposure_max_gain, r.auto_exposure_target / max(radiance_mean, 1.0)))
        a = 1.0 if r.auto_exposure_lag_frames <= 0 else 1.0 - math.exp(-1.0 / r.auto_exposure_lag_frames)
        self.ae_gain += a * (want - self.ae_gain)

    # ---- one pair -----------------------------------------------------------------------------
    def process(self, k: int, left: np.ndarray, right: np.ndarray, omega_cam: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        r = self.r
        if self.clean:
            return left, right
        self._restore(k)
        noisy = r.shot_noise > 0.0 or r.read_noise > 0.0
        h, w = self.sensor_rigs[0].height, self.sensor_rigs[0].width
        normal = unit_normal((2 * h, w), np.random.default_rng([self.seed, k, 5]).integers(2**31)) if noisy else None
        right = warp_right(right, self.H, self.maps)
        out, scene = [], 0.0
        for cam, img in enumerate((left, right)):
            x = img.astype(np.float32)
            x = motion_blur(x, self.rig, omega_cam, r.exposure_s)
            if self.lens is not None:
                x = self.lens.raw_image(x, cam)
            x = defocus(x, r.defocus_sigma_px)
            gain = self.ae_gain * (1.0 + r.gain_mismatch if cam == 1 else 1.0)
            x = cv2.multiply(x, self.gain_map[cam], scale=gain)
            if cam == 0:  # the light on the sensor (vignetting included) without the gain: what the AE meters
                scene = metered_brightness(x) / gain
            if normal is not None:
                x = sensor_noise(x, r, normal[cam * h : (cam + 1) * h])
            if self.offset[cam] is not None:
                x += self.offset[cam]
            x = tone_and_quantise(x, r)
            out.append(self.lens.rectify(x, cam) if self.lens is not None else x)
        self._auto_exposure(scene)
        self.last_k = k
        self._save(k)
        return out[0], out[1]


#: raised whenever an effect's code changes what it writes (part of a drive's fingerprint)
PIPELINE_VERSION = 3


def describe(r: Realism) -> dict[str, Any]:
    """The profile as sim_meta.json records it (with the pipeline's version)."""
    out = {k: (list(v) if isinstance(v, tuple) else v) for k, v in asdict(r).items()}
    offs = {"supersample": 1.0, "vertical_disparity_xy_px": 0.0}
    if not r.has_lens:
        offs.update({f.name: list(f.default) for f in fields(Realism) if f.name.startswith("lens_")})
    for key, off in offs.items():
        if out[key] == off:  # off, as before it existed: drives rendered then keep their fingerprint
            del out[key]
    return {"pipeline_version": PIPELINE_VERSION, **out}


#: the effects in pipeline order, for documentation and the benchmark
EFFECTS = ("calibration_homography", "saddle_maps", "motion_blur", "lens_rig", "defocus", "vignetting_map", "auto_exposure", "gain_mismatch",
           "fixed_pattern", "sensor_noise", "tone_and_quantise", "time_stamp_error", "scene_options")  # fmt: skip
