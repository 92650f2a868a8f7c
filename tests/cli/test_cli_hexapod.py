"""antmet hexapod: ik / fk / workspace JSON against the library, limits."""

from __future__ import annotations

import json
import re

import numpy as np
import pytest

import antenna_metrology as am
from antenna_metrology.hexapod import Hexapod, workspace


@pytest.fixture
def lab(run, tmp_path):
    run("twin", "init", tmp_path)
    cfg = tmp_path / "seed-hexapod-lab.toml"
    return cfg, Hexapod.from_config(am.load_config(cfg).hexapod)


def test_ik_fk_round_trip(run, lab):
    cfg, hx = lab
    pose = np.array([1.0, 2.0, 203.0, 0.5, 0.2, 0.1])
    r = run("hexapod", "ik", cfg, "--pose", ",".join(map(str, pose)), "--json")
    doc = json.loads(r.output)
    assert doc["status"] == "ok" and doc["violations"] == [] and doc["near_singular"] is False
    # IK: L_i = |t + R P_i - B_i|, the changes against the nominal lengths
    np.testing.assert_allclose(doc["lengths_mm"], hx.lengths(pose), rtol=0, atol=1e-12)
    np.testing.assert_allclose(
        doc["delta_lengths_mm"], hx.lengths(pose) - hx.nominal_lengths, rtol=0, atol=1e-12
    )
    assert doc["condition"] == pytest.approx(float(hx.condition(pose)), rel=1e-12)
    assert doc == json.loads(json.dumps(hx.command(pose).as_dict()))
    lengths = ",".join(repr(v) for v in doc["lengths_mm"])
    r = run("hexapod", "fk", cfg, "--lengths", lengths, "--json")
    doc = json.loads(r.output)
    assert doc["status"] == "ok" and doc["violations"] == []
    got = [doc["pose"][k] for k in ("x_mm", "y_mm", "z_mm", "rx_deg", "ry_deg", "rz_deg")]
    np.testing.assert_allclose(got, pose, rtol=0, atol=1e-9)
    assert 1 <= doc["iterations"] <= 12 and doc["residual_mm"] <= 1e-9


def test_ik_out_of_range_not_sent(run, lab):
    cfg, hx = lab
    # computed but refused: exit 3 (not 2, bad input), the result still printed
    r = run("hexapod", "ik", cfg, "--pose", "0,0,40,0,0,0", "--relative", "--json", code=3)
    assert "refused: pose out-of-range" in r.stderr
    doc = json.loads(r.stdout)
    assert doc["status"] == "out-of-range"
    assert doc["lengths_mm"] is None
    assert {v["limit"] for v in doc["violations"]} == {"strut_max_mm", "stroke_mm"}
    requested = hx.lengths(hx.pose_from_displacement([0, 0, 40.0, 0, 0, 0]))
    np.testing.assert_allclose(doc["requested_lengths_mm"], requested, rtol=0, atol=1e-12)
    excess = {(v["limit"], v["strut"]): v["excess"] for v in doc["violations"]}
    for i in range(6):
        assert excess["strut_max_mm", i] == pytest.approx(requested[i] - hx.strut_max_mm)
        assert excess["stroke_mm", i] == pytest.approx(
            abs(requested[i] - hx.nominal_lengths[i]) - hx.stroke_mm
        )
    near = doc["nearest_reachable"]
    assert 0 < near["fraction"] < 1
    # the stroke binds first: the nearest pose's largest strut change is the stroke
    assert np.abs(np.array(near["lengths_mm"]) - hx.nominal_lengths).max() == pytest.approx(
        hx.stroke_mm, abs=1e-6
    )


def test_workspace_plot(run, lab, tmp_path):
    cfg, hx = lab
    png = tmp_path / "ws.png"
    r = run("hexapod", "workspace", cfg, "--plot", png, "--json")
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    doc = json.loads(r.stdout)
    assert doc["plot"] == str(png)
    assert doc["ranges"] == json.loads(json.dumps(workspace(hx).as_dict()["ranges"]))
    # pure z: the stroke binds first (strut_max is nominal + 25 mm, the stroke 20 mm);
    # with height h and horizontal chord c, (h + z)^2 + c^2 = (L0 +- stroke)^2
    # (docs/hexapod.md: -23 / +22 mm); 1e-3 mm covers the joints' 4-decimal asymmetry
    h = hx.subreflector2platform_nominal[2]
    c = np.linalg.norm(hx.platform_joints_mm[:, :2] - hx.base_joints_mm[:, :2], axis=1)
    l0 = hx.nominal_lengths
    z_max = (np.sqrt((l0 + hx.stroke_mm) ** 2 - c**2) - h).min()
    z_min = (np.sqrt((l0 - hx.stroke_mm) ** 2 - c**2) - h).max()
    assert doc["ranges"]["z_mm"]["max"] == pytest.approx(z_max, abs=1e-3)
    assert doc["ranges"]["z_mm"]["min"] == pytest.approx(z_min, abs=1e-3)


def test_bad_lengths(run, lab):
    cfg, _ = lab
    r = run("hexapod", "fk", cfg, "--lengths", "1,2,3", code=2)
    assert "expected 6 finite numbers" in r.stderr


def test_ik_out_of_range_text_output_exits_refused(run, lab):
    cfg, _ = lab
    r = run("hexapod", "ik", cfg, "--pose", "0,0,40,0,0,0", "--relative", code=3)
    assert "status out-of-range" in r.stdout and "nearest reachable" in r.stdout
    assert r.stderr.startswith("antmet: refused: pose out-of-range")


def test_fk_without_solution_exits_refused(run, lab):
    cfg, _ = lab
    # struts far shorter than the joints' distance allow no pose: Newton cannot converge
    r = run("hexapod", "fk", cfg, "--lengths", "1,1,1,1,1,1", "--json", code=3)
    doc = json.loads(r.stdout)
    assert doc["status"] == "no-convergence"
    assert "did not converge" in r.stderr


def test_fk_beyond_limits_exits_refused(run, lab):
    cfg, hx = lab
    # reachable geometry, beyond the stroke: FK converges, the pose is out of range
    pose = hx.pose_from_displacement([0, 0, 40.0, 0, 0, 0])
    lengths = ",".join(repr(float(v)) for v in hx.lengths(pose))
    r = run("hexapod", "fk", cfg, "--lengths", lengths, "--json", code=3)
    doc = json.loads(r.stdout)
    assert doc["status"] == "out-of-range" and doc["residual_mm"] <= 1e-9
    got = [doc["pose"][k] for k in ("x_mm", "y_mm", "z_mm", "rx_deg", "ry_deg", "rz_deg")]
    np.testing.assert_allclose(got, pose, rtol=0, atol=1e-9)


def test_workspace_plot_into_a_missing_folder(run, lab, tmp_path, monkeypatch):
    cfg, _ = lab
    monkeypatch.chdir(tmp_path)
    r = run("hexapod", "workspace", cfg, "--plot", "nodir/ws.png", "--json")
    assert (tmp_path / "nodir" / "ws.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert json.loads(r.stdout)["plot"] == "nodir/ws.png"


def test_fk_refuses_zero_and_nan_lengths_exit_2(run, lab):
    # review 3 and 2: zero / huge lengths ran Newton and exited 0
    cfg, _ = lab
    r = run("hexapod", "fk", cfg, "--lengths", "0,0,0,0,0,0", "--json", code=2)
    assert "finite, > 0" in r.stderr
    # huge lengths: refused as out of range by the command line's numbers (1e100 bound)
    r = run("hexapod", "fk", cfg, "--lengths", ",".join(["1e308"] * 6), "--json", code=2)
    assert "out of range" in r.stderr


def test_ik_text_with_a_degenerate_pose_exits_refused(run, lab):
    # review 15: the absolute pose 0,0,0,... (platform on the base) crashed the
    # text output formatting a None condition number
    cfg, _ = lab
    r = run("hexapod", "ik", cfg, "--pose", "0,0,0,0,0,0", code=3)
    assert "condition not finite" in r.stdout
    # review 30: the refused text gives the nearest pose, not only its fraction
    assert "nearest reachable on the way: " in r.stdout and "% of the way, pose x " in r.stdout
    assert " z " in r.stdout.split("nearest reachable", 1)[1]


def test_compensate_refuses_absurd_pitch_ranges(run, tmp_path):
    # review 16: --pitch-deg 0:1e9:1e8 was accepted
    run("twin", "init", tmp_path)
    cfg = tmp_path / "seed-lab-compensation.toml"
    r = run("hexapod", "compensate", cfg, "--pitch-deg", "0:1e9:1e8", code=2)
    assert "within -90..180 deg" in r.stderr


def test_ik_violations_name_struts_l1_to_l6_with_units(run, examples_dir):
    r = run(
        "hexapod", "ik", examples_dir / "seed-hexapod-lab.toml",
        "--pose", "0,0,200,0,0,0", "--relative", code=3,
    )  # fmt: skip
    lines = [x for x in r.stdout.splitlines() if x.strip().startswith("strut ")]
    assert lines and all(x.split()[1].rstrip(":") in {f"L{i}" for i in range(1, 7)} for x in lines)
    # "strut L3: 99.96 mm beyond strut_max_mm": the excess with its unit, then the limit
    assert all(re.search(r": \S+ (mm|deg) (below|beyond) \w+$", x.rstrip()) for x in lines), lines


def test_violations_json_names_the_strut_as_printed(run, examples_dir):
    # review 5: the JSON numbered struts 0-5 while the text says L1-L6
    r = run(
        "hexapod", "ik", examples_dir / "seed-hexapod-lab.toml",
        "--pose", "0,0,200,0,0,0", "--relative", "--json", code=3,
    )  # fmt: skip
    import json

    vio = json.loads(r.stdout)["violations"]
    assert vio and all(v["strut_name"] == f"L{v['strut'] + 1}" for v in vio)
