"""Sensor presets against their data sheets, sensor files, and the beam layout read from the scans."""

import numpy as np
import pytest

from fact.beam_layout import detect_layout, preset_fit, ranked_fits, sensor_warning
from fact.cli import app
from fact.cliutil import run_app
from fact.errors import FactError
from fact.io.pointcloud import read_scan
from fact.sensors import SENSORS, SensorModel, get_sensor, read_sensor_file

REAL_HDL32 = "scenes/real/hdl32_pair"
REAL_OS128 = "scenes/real/os128_street"


def deg(name: str) -> np.ndarray:
    return np.rad2deg(get_sensor(name).elevations())


def test_presets_match_their_data_sheets():
    np.testing.assert_allclose(deg("vlp16"), np.arange(-15, 16, 2), atol=1e-9)  # every 2 deg
    np.testing.assert_allclose(deg("xt32"), np.arange(-16, 16, 1), atol=1e-9)  # every 1 deg
    for name, half in (("os0-64", 45.0), ("os1-32", 21.2), ("os1-64", 21.2), ("os2-64", 11.25)):  # 90/42.4/22.5 deg
        el = deg(name)
        assert el[0] == pytest.approx(-half) and el[-1] == pytest.approx(half)
        np.testing.assert_allclose(np.diff(el), 2 * half / (len(el) - 1))
    vlp32c = deg("vlp32c")
    assert len(vlp32c) == 32
    np.testing.assert_allclose(vlp32c[[0, -1]], [-25.0, 15.0])
    assert np.diff(vlp32c).min() == pytest.approx(1 / 3, abs=0.002)  # the densest, near the horizon
    pandar = deg("pandar64")
    assert len(pandar) == 64
    np.testing.assert_allclose(pandar[[0, -1]], [-24.897, 14.882])
    dense = np.diff(pandar[(pandar >= -6.1) & (pandar <= 2.1)])
    np.testing.assert_allclose(dense, 0.167, atol=0.01)  # every 0.167 deg from -6 to +2
    os128 = deg("os128")  # the unit in scenes/real: its metadata's beam altitudes
    assert len(os128) == 128
    np.testing.assert_allclose(os128[[0, 64, 65, -1]], [-21.82, -0.28, 0.07, 20.95])
    for s in SENSORS.values():
        assert len(s.elevations()) == s.beams and (np.diff(s.elevations()) > 0).all()
        assert SensorModel.from_dict(s.to_dict()) == s  # scene.yaml round trip


def _write(tmp_path, text: str, name="lidar.yaml"):
    p = tmp_path / name
    p.write_text(text)
    return p


def test_a_sensor_file_reads_as_a_sensor_model(tmp_path):
    even = read_sensor_file(_write(tmp_path, "beams: 16\nfov_deg: [-15, 15]\nmax_range_m: 100\nrate_hz: 10\n"))
    assert even.name == "lidar" and even.beams == 16
    np.testing.assert_allclose(np.rad2deg(even.elevations()), np.arange(-15, 16, 2), atol=1e-9)
    listed = get_sensor(str(_write(tmp_path, "name: roof\nelevations_deg: [2, -10, 0.5]\nmax_range_m: 80\n"
                                             "rate_hz: 20\nmin_range_m: 2\n", "roof.yaml")))  # fmt: skip
    np.testing.assert_allclose(np.rad2deg(listed.elevations()), [-10, 0.5, 2])
    assert (listed.name, listed.rate_hz, listed.min_range_m) == ("roof", 20, 2)


@pytest.mark.parametrize(
    "text, needle",
    [
        ("beams: 16\nmax_range_m: 100\nrate_hz: 10\n", "give the beam layout"),
        ("beams: 16\nfov_deg: [-15, 15]\nelevations_deg: [1, 2]\nmax_range_m: 100\nrate_hz: 10\n", "not both"),
        ("beams: 16\nfov_deg: [15, -15]\nmax_range_m: 100\nrate_hz: 10\n", "fov_deg"),
        ("beams: 16\nfov_deg: [-15, 15]\nrate_hz: 10\n", "max_range_m"),
        ("beams: 16\nfov_deg: [-15, 15]\nmax_range_m: 100\nrate_hz: 10\nbeam: 3\n", "beam"),
        ("elevations_deg: [1, 1, 2]\nmax_range_m: 100\nrate_hz: 10\n", "twice"),
        ("beams: 16\nfov_deg: [-15, 15]\nmax_range_m: 1\nmin_range_m: 2\nrate_hz: 10\n", "min_range_m"),
        ("beams: [16\n", "unreadable YAML"),
        ("- 16\n", "must be a YAML mapping"),
    ],
)
def test_a_bad_sensor_file_is_refused_in_one_line(tmp_path, text, needle):
    path = _write(tmp_path, text)
    with pytest.raises(FactError, match=needle) as err:
        get_sensor(str(path))
    assert str(path) in str(err.value) and "\n" not in str(err.value)


def test_an_unknown_preset_names_the_presets_and_the_file_option():
    with pytest.raises(FactError, match="vlp16.*SENSOR.yaml"):
        get_sensor("vlp-16")
    with pytest.raises(FactError, match="sensor file not found"):
        get_sensor("missing.yaml")


@pytest.fixture(scope="module")
def worlds():
    from fact.sim.worlds import build_world

    return {style: build_world(style, seed=3, length_m=120) for style in ("urban", "highway")}


@pytest.mark.parametrize("style", ["urban", "highway"])  # on a highway the beams above the horizon see nothing
@pytest.mark.parametrize("name", sorted(SENSORS))
def test_simulated_scans_of_every_preset_are_recognised_as_it_and_only_it(worlds, style, name):
    from fact.geometry import from_xyz_rpy
    from fact.sim.lidar import Lidar

    world = worlds[style]
    x, y = world.path[40]
    pose = from_xyz_rpy(x, y, world.terrain.height(np.array([[x, y]]))[0] + 1.8, 0, 0, 0)
    layout = detect_layout([Lidar(world, SENSORS[name], seed=3).scan(pose, np.random.default_rng(3)).points])
    fits = ranked_fits(layout)
    assert fits[0].name == name and [f.name for f in fits if f.fits] == [name], [f.to_json() for f in fits[:3]]
    assert sensor_warning(layout, SENSORS[name]) is None


def test_the_real_scans_are_recognised_within_a_fifth_of_a_degree():
    for files, name in (([f"{REAL_HDL32}/target.ply"], "hdl32"), ([f"{REAL_OS128}/scan_0.ply"], "os128")):
        layout = detect_layout([read_scan(f).points for f in files])
        assert layout.beams == SENSORS[name].beams
        assert np.abs(layout.elevations_deg - deg(name)).max() < 0.2
        assert ranked_fits(layout)[0].name == name
    # the Ouster's sensor frame sits 36.18 mm below its lidar frame (the unit's metadata): found
    assert layout.vertical_offset_m == pytest.approx(0.036, abs=0.005)


def test_a_mismatching_preset_is_named_with_the_one_that_fits():
    layout = detect_layout([read_scan(f"{REAL_HDL32}/target.ply").points])
    assert not preset_fit(layout, SENSORS["vlp16"]).fits
    warning = sensor_warning(layout, SENSORS["vlp16"])
    assert "32 beam rings" in warning and "--sensor hdl32" in warning
    assert "no beam rings" in sensor_warning(detect_layout([np.zeros((10, 3))]), SENSORS["hdl32"])


def test_an_import_with_a_mismatching_preset_warns_and_keeps_the_check(tmp_path, capsys):
    from fact.io.scene import load_scene

    out = tmp_path / "scene"
    argv = ["import", "folder", REAL_OS128, "--poses", f"{REAL_OS128}/poses_ouster_kitti.txt", "--sensor", "hdl32",
            "--out", str(out)]  # fmt: skip
    assert run_app(app, "fact", argv) == 0
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and err.startswith("fact: warning: ") and "--sensor os128" in err
    check = load_scene(out).meta["beam_layout"]
    assert check["beams"] == 128 and check["best_preset"]["name"] == "os128" and check["warning"]
    argv[argv.index("hdl32")] = "os128"
    argv[-1] = str(tmp_path / "fits")
    assert run_app(app, "fact", argv) == 0
    assert "warning" not in capsys.readouterr().err
    assert load_scene(tmp_path / "fits").meta["beam_layout"]["warning"] is None


def test_fact_sensor_detect_prints_the_rings_and_the_fit(tmp_path, capsys):
    assert (
        run_app(app, "fact", ["sensor", "detect", REAL_HDL32, "--sensor", "hdl32", "--json", str(tmp_path / "d.json")])
        == 0
    )
    out = capsys.readouterr().out
    assert "32 beam rings" in out and "best fit: hdl32" in out and "hdl32 fits these scans" in out
    assert (tmp_path / "d.json").is_file()
    assert run_app(app, "fact", ["sensor", "list"]) == 0
    listing = capsys.readouterr().out
    assert all(name in listing for name in SENSORS)


def test_a_recipe_simulates_any_preset_and_its_sensor_enters_the_cache_key(tmp_path, monkeypatch):
    from dataclasses import replace

    import yaml

    from fact.sim.cache import recipe_digest
    from fact.sim.recipe import Recipe
    from fact.sim.simulate import simulate_scans

    recipe = {"name": "puck", "seed": 2, "sensor": "vlp16", "world": {"style": "carpark", "seed": 2, "length_m": 80},
              "drive": {"speed_mps": 5, "n_scans": 2, "scan_every": 3}, "registration": {"loop_radius_m": 0}}  # fmt: skip
    scene = simulate_scans(Recipe.model_validate(recipe), progress=False)
    assert scene.sensor == SENSORS["vlp16"]
    assert ranked_fits(detect_layout([s.points for s in scene.scans]))[0].name == "vlp16"
    (tmp_path / "r.yaml").write_text(yaml.safe_dump(recipe))
    before = recipe_digest(tmp_path / "r.yaml")
    monkeypatch.setitem(SENSORS, "vlp16", replace(SENSORS["vlp16"], max_range_m=90.0))  # the preset revised
    assert recipe_digest(tmp_path / "r.yaml") != before  # the same recipe file: a new scene
