"""Optional effects, all off by default: moving cars, varying light, exposure changes, sensor noise."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from sim.drive import simulate
from sim.scenario import load_scenario
from tests.sim.conftest import scenario_path

pytestmark = pytest.mark.render
SIZE = (320, 240)


def _images(drive, k: int) -> np.ndarray:
    return cv2.imread(str(drive / "image_00" / "data" / f"{k:010d}.png"), cv2.IMREAD_GRAYSCALE).astype(float)


def _run(tmp_path, name, frames=8, **changes):
    sc = load_scenario(scenario_path("straight_200m"))
    for key, value in changes.items():
        setattr(sc, key, value)
    return simulate(sc, tmp_path / name, frames=frames, size=SIZE, progress=False)


def test_defaults_are_off():
    sc = load_scenario(scenario_path("straight_200m"))
    assert sc.traffic.moving_cars == 0 and not sc.lighting.varying
    assert sc.camera.noise_sigma == 0 and sc.camera.exposure_variation == 0


def test_effects_change_the_images_and_only_the_images(tmp_path):
    from sim.scenario import CameraOptions, LightingOptions, TrafficOptions

    base = _run(tmp_path, "base")
    traffic = _run(tmp_path, "traffic", traffic=TrafficOptions(moving_cars=3, spacing=25.0))
    light = _run(tmp_path, "light", lighting=LightingOptions(varying=True))
    noisy = _run(tmp_path, "noise", camera=CameraOptions(noise_sigma=3.0))
    for other in (traffic, light, noisy):
        assert (other / "oxts" / "data" / "0000000005.txt").read_text() == (base / "oxts" / "data" / "0000000005.txt").read_text()
    assert json.loads((traffic / "sim_meta.json").read_text())["moving_cars"] == 3
    # oncoming cars appear somewhere in the view in these frames
    assert max(np.abs(_images(traffic, k) - _images(base, k)).max() for k in range(8)) > 50
    assert np.abs(_images(light, 7) - _images(base, 7)).mean() > 0.2
    diff = _images(noisy, 3) - _images(base, 3)
    assert 2.5 < diff.std() < 3.5 and abs(diff.mean()) < 0.3


def test_exposure_variation_scales_brightness(tmp_path):
    from sim.scenario import CameraOptions

    base = _run(tmp_path, "base", frames=60)
    varied = _run(tmp_path, "exposure", frames=60, camera=CameraOptions(exposure_variation=0.3))
    ratios = [_images(varied, k).mean() / _images(base, k).mean() for k in (10, 30, 59)]
    assert max(abs(r - 1.0) for r in ratios) > 0.03
