"""Scenario files: every shipped file loads; bad files fail with the file (and segment) named."""

from __future__ import annotations

import ast
from pathlib import Path

import numpy as np
import pytest

from sim.scenario import ScenarioError, load_scenario
from tests.sim.conftest import REPO, SCENARIOS, SHORT


def test_every_shipped_scenario_loads_and_builds(monkeypatch, tmp_path):
    monkeypatch.setenv("STEREOVO_KITTI", str(tmp_path))  # replays need a KITTI root to load
    names = {p.stem for p in SCENARIOS.glob("*.toml")}
    assert set(SHORT) <= names
    for p in sorted(SCENARIOS.glob("*.toml")):
        sc = load_scenario(p)
        assert sc.name == p.stem
        if sc.route["type"] == "scripted":
            route, timing, _, _ = sc.build()
            duration = timing.time_at(route.length)
            if p.stem in SHORT:
                assert 20.0 <= duration <= 40.0, f"{p.name}: {duration:.1f} s"


def _write(tmp_path: Path, text: str) -> Path:
    p = tmp_path / "bad.toml"
    p.write_text(text)
    return p


GOOD = '[route]\nsegments = [ { straight = 50 } ]\n'


def test_expectations_table_is_ignored_and_not_part_of_the_fingerprint(tmp_path):
    a = load_scenario(_write(tmp_path, GOOD))
    b = load_scenario(_write(tmp_path, GOOD + '\n[expectations]\nvo_nhc_relative_horizontal_pct = 0.5\nanything = "x"\n'))
    assert a.fingerprint() == b.fingerprint()
    c = load_scenario(_write(tmp_path, '[route]\nsegments = [ { straight = 51 } ]\n'))
    assert c.fingerprint() != a.fingerprint()


@pytest.mark.parametrize(
    "text,message",
    [
        ("[route]\nsegments = [ { straight = 50 } ]\n[wheather]\nsun = 1\n", "unknown keys or tables"),
        ("[route]\nsegments = [ { straight = 50 }, { spiral = 3 } ]\n", "segment 1"),
        ("[route]\nsegments = [ { turn = 90, radius = 1 } ]\n", "segment 0 (turn) radius"),
        ("[route]\nsegments = [ { roundabout = 45 } ]\n", "exit must be"),
        ("[route]\nsegments = []\n", "non-empty"),
        ("[route]\ntype = 'replay'\noxts = '/abs/path'\n", "relative to the KITTI root"),
        ("[route]\nsegments = [ { straight = 50 } ]\n[camera]\nmount_rpy_deg = [0, 1]\n", "mount_rpy_deg"),
        ("[route]\nsegments = [ { straight = 50 } ]\n[speed]\ncruise = 'fast'\n", "speed.cruise"),
        ("route = [\n", "not valid TOML"),
        ("size = [10, 10]\n[route]\nsegments = [ { straight = 50 } ]\n", "size"),
        # a route that drives nowhere made a drive in which the car still went 2.2 m
        ("[route]\nsegments = [ { stop = 5 } ]\n", "drives 0.0 m"),
        ("[route]\nsegments = [ { straight = 0.5 }, { grade = 3 } ]\n", "drives 0.5 m"),
    ],
)
def test_bad_scenarios_name_the_file_and_the_fault(tmp_path, text, message):
    p = _write(tmp_path, text)
    with pytest.raises(ScenarioError) as exc:
        load_scenario(p)
    assert str(p) in str(exc.value) and message in str(exc.value)


def test_missing_file_and_missing_kitti_root(tmp_path, monkeypatch):
    with pytest.raises(ScenarioError, match="file not found"):
        load_scenario(tmp_path / "nope.toml")
    p = _write(tmp_path, "[route]\ntype = 'replay'\noxts = 'reference/oxts/x'\n")
    with pytest.raises(ScenarioError, match="KITTI"):
        load_scenario(p, kitti_root=tmp_path / "absent")


def test_sim_never_imports_the_estimator():
    """sim/ and the estimator meet only in files on disk (and the CLI)."""
    for path in (REPO / "sim").rglob("*.py"):
        tree = ast.parse(path.read_text())
        for node in ast.walk(tree):
            names = [a.name for a in node.names] if isinstance(node, ast.Import) else [node.module or ""] if isinstance(node, ast.ImportFrom) else []
            assert not any(n == "stereovo" or n.startswith("stereovo.") for n in names), f"{path} imports {names}"


@pytest.mark.parametrize("name,length,frames", [("residential_1", 2205.0, 2762), ("residential_2", 4129.0, 5177), ("residential_3", 5060.0, 4663)])
def test_long_routes_have_the_papers_lengths_and_frame_counts(name, length, frames):
    sc = load_scenario(SCENARIOS / f"{name}.toml")
    route, timing, _, _ = sc.build()
    assert sc.frames == frames
    assert abs(route.length - length) / length < 0.01
    # the car reaches the end of the route within 1 % of the drive's duration
    assert abs(timing.time_at(route.length) * sc.rate_hz - frames) / frames < 0.01


def _house_distances(sc) -> np.ndarray:
    """Each house's centre's distance from the driven path (m) in the scenario's world."""
    from scipy.spatial import cKDTree

    from sim import props
    from sim.world import World

    route = sc.build()[0]
    world = World(route, sc.world, sc.seed)
    centres = [args[0][:2] for items in world.items.values() for fn, args in items if fn is props.house]
    return cKDTree(route.xy).query(np.array(centres))[0] if centres else np.zeros(0)


def test_front_yards_bring_the_houses_to_the_pavement(tmp_path):
    """[world] front_yard = [least, most] sets how far behind the pavement the houses stand: at [0, 2]
    (the twins' streets, with their trees and fences) the houses stand nearer the road than with the
    default style's 2.5-6.5 m (2.8 m by the median here), and most lots keep a house (39 of 51 here;
    where a tree or lamp stands in front there is none): a house nearer than the clearance kept around
    it keeps that clearance in the pavement's strip, and such a lot has no front fence. Without either,
    7 houses were left of 51."""
    route = "[route]\nsegments = [ { straight = 400 } ]\n[world]\ntrees = 0.3\nfences = 0.3\n"
    default = load_scenario(_write(tmp_path, route))
    near = load_scenario(_write(tmp_path, route + "front_yard = [0.0, 2.0]\n"))
    assert near.world.front_yard == (0.0, 2.0) and near.fingerprint() != default.fingerprint()
    d_default, d_near = _house_distances(default), _house_distances(near)
    assert len(d_default) >= 20
    assert len(d_near) >= 0.6 * len(d_default)
    assert np.median(d_default) - np.median(d_near) > 2.0


@pytest.mark.parametrize("value,message", [("1.0", "must be [least, most]"), ("[1.0]", "must be [least, most]"),
                                           ("[3.0, 1.0]", "least is above its most"), ("[0.0, 30.0]", "outside")])
def test_bad_front_yards_are_named(tmp_path, value, message):
    p = _write(tmp_path, f"[route]\nsegments = [ {{ straight = 50 }} ]\n[world]\nfront_yard = {value}\n")
    with pytest.raises(ScenarioError) as exc:
        load_scenario(p)
    assert "front_yard" in str(exc.value) and message in str(exc.value)


def test_named_world_styles(tmp_path):
    """[world] style = "kitti" is the real streets' style (sim.world.STYLES) and its keys still
    override it; an unknown style names the key and the known ones, in the scenario and in simulate."""
    from sim.drive import simulate
    from sim.world import STYLES

    route = "[route]\nsegments = [ { straight = 50 } ]\n[world]\n"
    assert load_scenario(_write(tmp_path, route + 'style = "kitti"\n')).world == STYLES["kitti"]
    assert load_scenario(_write(tmp_path, route)).world == STYLES["suburban"]
    over = load_scenario(_write(tmp_path, route + 'style = "kitti"\ntrees = 0.9\n')).world
    assert over.trees == 0.9 and over.front_yard == STYLES["kitti"].front_yard
    p = _write(tmp_path, route + 'style = "alpine"\n')
    with pytest.raises(ScenarioError, match=r"world.style = 'alpine' is not a world style \(known: kitti, suburban\)"):
        load_scenario(p)
    with pytest.raises(ScenarioError, match="--world-style = 'alpine'"):
        simulate(_write(tmp_path, route), tmp_path / "out", world_style="alpine", progress=False)
    assert not (tmp_path / "out").exists()
