"""The antmet command line: exit codes, one-line errors, JSON output."""

from __future__ import annotations

import json
import subprocess
import sys

from antenna_metrology import __version__


def test_version(run):
    r = run("--version")
    assert r.exit_code == 0 and __version__ in r.output


def test_groups_exist(run):
    r = run("--help")
    for group in ("config", "twin", "psd", "fbg", "hexapod", "encoders", "monitor", "data"):
        assert group in r.output


def test_twin_init_then_config_check(run, tmp_path):
    r = run("twin", "init", str(tmp_path), "--json")
    assert r.exit_code == 0
    written = json.loads(r.output)["written"]
    assert len(written) == 7
    for path in written:
        r = run("config", "check", path, "--json")
        assert r.exit_code == 0, r.output
        doc = json.loads(r.output)
        assert doc["valid"] is True and doc["sections"]
    r = run("twin", "init", str(tmp_path))
    assert r.exit_code == 2 and "exists already" in r.stderr


def test_config_check_bad_file_exit_2_one_line_each(run, tmp_path):
    p = tmp_path / "bad.toml"
    p.write_text('[telescope]\nname = "x"\n[psd]\nfiring = "sometimes"\n')
    r = run("config", "check", str(p))
    assert r.exit_code == 2
    assert r.stdout == ""
    lines = r.stderr.strip().splitlines()
    assert all(line.startswith(f"antmet: error: {p}: [psd") for line in lines)
    assert any("[psd.firing]" in line for line in lines)
    assert any("[psd.detectors]" in line and "missing" in line for line in lines)


def test_data_check(run, tmp_path):
    p = tmp_path / "cal.csv"
    p.write_text("beam,x_mm,y_mm,z_mm\nl1,1,2,3\n")
    r = run("data", "check", "beams", str(p), "--json")
    assert r.exit_code == 0 and json.loads(r.output)["rows"] == 1
    p.write_text("beam,x_mm,y_mm,z_mm\nl1,1,2,oops\n")
    r = run("data", "check", "beams", str(p))
    assert r.exit_code == 2
    assert r.stderr.count("\n") == 1
    assert "line 2 (row 1), column 'z_mm': expected a number, got 'oops'" in r.stderr


def test_demo_json(run, tmp_path):
    r = run("demo", "--json", "--frames", "200", "--workdir", str(tmp_path))
    assert r.exit_code == 0
    doc = json.loads(r.output)
    assert doc["table2"]["rigid"]["translation_error_mm"] < 1e-9
    assert doc["roundtrip"]["identical"] is True


def test_console_script_installed():
    # the installed entry point, as a user runs it
    r = subprocess.run(
        [sys.executable, "-m", "antenna_metrology.cli.main", "--version"],
        capture_output=True,
        text=True,
        check=False,
    )
    assert r.returncode == 0 and __version__ in r.stdout
