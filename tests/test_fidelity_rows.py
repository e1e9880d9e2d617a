"""bench.fidelity's street rows and set rows: where the walls stand, and rows set from the real
drive are shown but not counted as met or not."""

from __future__ import annotations

import numpy as np

from bench.fidelity import markdown, street_cross_section


def test_the_street_rows_are_the_walls_not_the_cars_or_the_road():
    """Facades 6 m left and 4 m right, 2-3 m above the camera (camera y down), 5-25 m ahead; parked
    cars (at the camera's height) at 2 m and the road (1.6 m below it) everywhere: only the walls count.
    Counting the cars too (the mutant) would put the right wall at 2 m."""
    rng = np.random.default_rng(1)
    n = 400
    z = rng.uniform(5.0, 25.0, n)
    walls = np.c_[np.r_[np.full(n // 2, -6.0), np.full(n // 2, 4.0)], rng.uniform(-3.0, -2.0, n), z]
    cars = np.c_[np.full(n, 2.0), rng.uniform(-0.5, 0.5, n), z]
    road = np.c_[rng.uniform(-8.0, 8.0, n), np.full(n, 1.6), z]
    far = np.c_[np.full(50, 1.0), np.full(50, -2.5), np.full(50, 60.0)]  # beyond 30 m: not the street's walls
    rows = street_cross_section([walls[: n // 3], np.vstack([walls[n // 3 :], cars, road, far])])
    assert rows == {"wall_left_m": 6.0, "wall_right_m": 4.0}
    assert np.isnan(street_cross_section([road])["wall_left_m"])


def _entry(street: dict) -> dict:
    return {"frames": 10, "image": {"grey_mean": 100.0}, "features": {}, "vo": {"against": "x"}, "street": street}


def test_set_rows_are_shown_but_not_counted():
    real = _entry({"wall_left_m": 7.0, "wall_right_m": 5.0})
    twin = _entry({"wall_left_m": 7.0, "wall_right_m": 50.0})  # one set row far off, one on
    text = markdown({"d": {"label": "drive", "real": real, "kitti": twin}}, ["kitti"])
    assert "| street.wall_right_m | 5 | 50 | 10.00 | set |" in text
    assert "| kitti | 1 / 1 |" in text  # grey_mean alone is counted


def test_vertical_disparity_xy_is_the_corner_field_alone():
    """Rows shifted by 0.3 + 0.2 x - 0.1 y + 6 x y: the fit returns 6; a constant shift or a roll (a
    slope along x) alone returns 0 (a mutant fitting dv on x y without the other terms would not)."""
    from bench.fidelity import vertical_disparity_xy

    rng = np.random.default_rng(2)
    x, y = rng.uniform(-0.85, 0.85, 3000), rng.uniform(-0.1, 0.3, 3000)  # more rows below the centre, as on KITTI
    noise = 0.2 * rng.standard_normal(3000)
    assert abs(vertical_disparity_xy(x, y, 0.3 + 0.2 * x - 0.1 * y + 6.0 * x * y + noise) - 6.0) < 0.2
    assert abs(vertical_disparity_xy(x, y, -0.35 + 0.5 * x + noise)) < 0.2


def test_border_ratios_see_softer_borders():
    """bench.fidelity's border_sharpness_ratio: about 1 for a texture alike everywhere, below for one whose
    borders are blurred (the mutant the row must tell apart)."""
    import cv2
    import numpy as np

    from bench.fidelity import border_ratios

    rng = np.random.default_rng(0)
    img = rng.uniform(0, 255, (256, 1280)).astype(np.uint8)
    soft = img.copy()
    for cols in (slice(0, 128), slice(1152, 1280)):
        soft[:, cols] = cv2.GaussianBlur(img[:, cols], (0, 0), 1.0)
    assert 0.9 < border_ratios([img])["border_sharpness_ratio"] < 1.1
    assert border_ratios([soft])["border_sharpness_ratio"] < 0.5
