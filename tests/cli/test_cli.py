"""The antmet command line: exit codes, one-line errors, JSON output."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from antenna_metrology import __version__


def test_version(run):
    assert run("--version").output.strip() == f"antmet, version {__version__}"


def test_groups_exist(run):
    r = run("--help")
    for group in ("config", "twin", "psd", "fbg", "hexapod", "encoders", "monitor", "data"):
        assert group in r.output


def test_twin_init_then_config_check(run, tmp_path):
    from antenna_metrology import load_example
    from antenna_metrology.config import EXAMPLES

    r = run("twin", "init", str(tmp_path), "--json")
    written = json.loads(r.output)["written"]
    # one file per bundled example, named after it
    assert sorted(Path(w).name for w in written) == sorted(f"{n}.toml" for n in EXAMPLES)
    for path in written:
        doc = json.loads(run("config", "check", path, "--json").output)
        # the sections the check reports are exactly those the example has
        assert doc["valid"] is True
        assert doc["sections"] == load_example(Path(path).stem).sections()
    r = run("twin", "init", str(tmp_path), code=2)
    assert "exists already" in r.stderr


def test_config_check_bad_file_exit_2_one_line_each(run, tmp_path):
    p = tmp_path / "bad.toml"
    p.write_text('[telescope]\nname = "x"\n[psd]\nfiring = "sometimes"\n')
    r = run("config", "check", str(p), code=2)
    assert r.stdout == ""
    lines = r.stderr.strip().splitlines()
    assert all(line.startswith(f"antmet: error: {p}: [psd") for line in lines)
    assert any("[psd.firing]" in line for line in lines)
    assert any("[psd.detectors]" in line and "missing" in line for line in lines)


def test_data_check(run, tmp_path):
    p = tmp_path / "cal.csv"
    p.write_text("beam,x_mm,y_mm,z_mm\nl1,1,2,3\n")
    r = run("data", "check", "beams", str(p), "--json")
    assert json.loads(r.output)["rows"] == 1
    p.write_text("beam,x_mm,y_mm,z_mm\nl1,1,2,oops\n")
    r = run("data", "check", "beams", str(p), code=2)
    assert r.stderr.count("\n") == 1
    assert "line 2 (row 1), column 'z_mm': expected a number, got 'oops'" in r.stderr


def test_demo_validation_json(run, tmp_path):
    r = run("demo", "--validation", "--json", "--frames", "200", "--workdir", str(tmp_path))
    doc = json.loads(r.output)
    assert doc["table2"]["rigid"]["translation_error_mm"] < 1e-9
    assert doc["table2"]["solutions"]["status"] == "ambiguous"
    assert "roundtrip" not in doc  # a developer self-check, not a result (issue 15 item 9)


@pytest.mark.slow
def test_demo_runs_the_monitor_with_a_fault(run, tmp_path):
    # 6 s instead of 30: the grating stuck from 3 s on
    r = run("demo", "--json", "--duration", "6", "--workdir", str(tmp_path))
    doc = json.loads(r.output)
    assert (tmp_path / "monitor.db").exists()
    ch = doc["chains"]
    assert set(ch) == {"psd", "fbg", "fusion", "hexapod", "encoders"}
    assert ch["psd"]["samples"] > 0 and ch["psd"]["solves"] > 0
    assert len(ch["psd"]["rms"]) == 6 and len(ch["psd"]["mean_sigma"]) == 6
    f = doc["fault"]
    assert f["sensor"] == "leg1-a" and f["injected_t_s"] is not None
    assert any(d["detail"] == {"sensor": "leg1-a", "kind": "stuck"} for d in f["detected"])
    assert set(f["statuses_after"]["fbg"]) == {"degraded"}
    assert set(f["statuses_after"]["psd"]) == {"ok"}


def test_console_script_installed(tmp_path):
    # the installed entry point, as a user runs it: beside this interpreter (the venv's bin)
    antmet = Path(sys.executable).with_name("antmet")
    assert antmet.exists(), f"{antmet}: the console script is not installed"
    r = subprocess.run([antmet, "--version"], capture_output=True, text=True, check=False)
    assert (r.returncode, r.stdout.strip()) == (0, f"antmet, version {__version__}")
    bad = tmp_path / "bad.toml"
    bad.write_text("[psd]\nnoise_um = -1\n")
    r = subprocess.run([antmet, "config", "check", bad], capture_output=True, text=True)
    assert r.returncode == 2 and r.stdout == ""
    assert f"antmet: error: {bad}: [psd.noise_um] unknown key" in r.stderr
    assert "Traceback" not in r.stderr


def test_config_check_warns_of_fbg_legs_without_redundancy(run, tmp_path):
    import re

    from antenna_metrology.config import example_text

    # the bundled lab layout has two spare gratings per leg: no warning
    good = tmp_path / "lab.toml"
    good.write_text(example_text("seed-fbg-lab"))
    assert json.loads(run("config", "check", good, "--json").output)["warnings"] == []
    # drop the spares of leg1 (-g, -h): six gratings fix the six end-load unknowns exactly
    text = re.sub(
        r"\[\[fbg\.sensors\]\]\nname = \"leg1-[gh]\"\n(?:[^\[\n][^\n]*\n)*\n?",
        "",
        example_text("seed-fbg-lab"),
    )
    bare = tmp_path / "bare.toml"
    bare.write_text(text)
    r = run("config", "check", bare)
    assert "antmet: warning:" in r.stderr
    assert (
        "[fbg] leg1: 6 gratings, no redundancy: faults on this leg cannot be detected" in r.stderr
    )
    assert "leg2" not in r.stderr and "valid" in r.stdout


def test_config_check_compiles_each_section(run, tmp_path, monkeypatch):
    # a schema-valid section that its chain refuses is bad input, named with file and section
    from antenna_metrology import hexapod
    from antenna_metrology.config import example_text
    from antenna_metrology.errors import InputError

    def refuse(section):
        raise InputError("platform joints coincide")

    monkeypatch.setattr(hexapod.Hexapod, "from_config", staticmethod(refuse))
    p = tmp_path / "hx.toml"
    p.write_text(example_text("seed-hexapod-lab"))
    r = run("config", "check", p, code=2)
    assert r.stderr == f"antmet: error: {p}: [hexapod] platform joints coincide\n"


def test_monitor_refuses_a_store_another_monitor_holds(tmp_path):
    """One writer per store: the lock file, held by a live monitor process."""
    import fcntl

    store = tmp_path / "m.db"
    lock = open(tmp_path / "m.db.lock", "a+")  # what a running monitor holds
    fcntl.flock(lock.fileno(), fcntl.LOCK_EX)
    lock.write("4242")
    lock.flush()
    from antenna_metrology.config.examples import example_text

    cfg = tmp_path / "c.toml"
    cfg.write_text(example_text("seed-elevation-lab"))
    from click.testing import CliRunner

    from antenna_metrology.cli.main import cli

    r = CliRunner().invoke(
        cli, ["monitor", str(cfg), "--source", "tcp", "--store", str(store), "--duration", "1"]
    )
    lock.close()
    assert r.exit_code == 2 and "another monitor (pid 4242)" in r.output


def test_demo_validation_tells_the_story_in_engineering_units(run, tmp_path):
    # issue 15 item 9: the Table 2 ambiguity said plainly, the paper fit's error measured on
    # its printed angles (2.9968, 1.9996, 3.9547 vs 3, 2, 4 deg: 0.04528 deg = 163.0 arcsec,
    # see tests/twin/test_demo.py for the scipy check), no developer self-check
    r = run("demo", "--validation", "--frames", "200", "--workdir", str(tmp_path))
    out = " ".join(r.output.split())  # the paragraphs are wrapped
    assert "4 poses facing the beams fit the three spots exactly" in out
    assert "163.0 arcsec from the truth" in out
    assert "identical" not in out and "e-0" not in out.split("round-off")[-1]
    # the Monte Carlo in µm / arcsec with 4 significant digits, beside the bound
    line = next(x for x in r.output.splitlines() if x.strip().startswith("Cramer-Rao bound"))
    assert line.split()[2:4] == ["0.3005", "µm"]  # sigma_x of the telescope-110m PSDs


def test_data_check_applies_the_streaming_commands_order_rule(run, tmp_path):
    # review of issue 11: data check accepted unsorted spots that psd solve refuses
    head = "frame,t_s,detector,beam,u_mm,v_mm\n"
    p = tmp_path / "s.csv"
    p.write_text(head + "1,0.1,psd1,l1,0,0\n0,0,psd1,l1,0,0\n")
    r = run("data", "check", "spots", str(p), code=2)
    assert "line 3 (row 2), column 'frame': rows out of order (0 after 1)" in r.stderr
    p.write_text(head + "0,0,psd1,l1,0,0\n")
    assert "1 row," in run("data", "check", "spots", str(p)).output


def test_an_output_naming_an_input_is_refused_before_any_work(run, tmp_path):
    # review of issue 11: "-o equal to the input overwrites the input"
    from antenna_metrology.config import example_text

    cfg = tmp_path / "t.toml"
    cfg.write_text(example_text("telescope-110m"))
    spots = tmp_path / "s.csv"
    spots.write_text("frame,t_s,detector,beam,u_mm,v_mm\n")
    before = spots.read_bytes()
    alias = tmp_path / "sub" / ".." / "s.csv"
    (tmp_path / "sub").mkdir()
    r = run("psd", "solve", str(cfg), str(spots), "-o", str(alias), code=2)
    assert f"-o {alias} is also the input {spots}: it would be overwritten" in r.stderr
    assert spots.read_bytes() == before


def test_every_command_with_file_inputs_and_outputs_is_guarded():
    import click

    from antenna_metrology.cli.common import OutputFile
    from antenna_metrology.cli.main import cli

    def walk(cmd, path):
        if isinstance(cmd, click.Group):
            for name, sub in cmd.commands.items():
                yield from walk(sub, [*path, name])
        else:
            yield " ".join(path), cmd

    guarded = 0
    for name, cmd in walk(cli, []):
        outs = [p for p in cmd.params if isinstance(p.type, OutputFile)]
        ins = [
            p
            for p in cmd.params
            if isinstance(p.type, click.Path)
            and not isinstance(p.type, OutputFile)
            and p.type.file_okay  # a folder (an archive) cannot be a file output
        ]
        if outs and (ins or len(outs) > 1):
            assert hasattr(cmd.callback, "__wrapped__"), name
            guarded += 1
    assert guarded >= 10  # psd, fbg, hexapod, encoders, pointing, twin, export ...


def test_two_outputs_naming_one_file_are_refused(run, tmp_path):
    # review 5: "-o w.csv --pitches-out w.csv" exited 0 with the wavelengths lost
    from antenna_metrology.config import example_text

    cfg = tmp_path / "lab.toml"
    cfg.write_text(example_text("seed-fbg-lab"))
    w = tmp_path / "w.csv"
    r = run("fbg", "simulate", cfg, "--pitch-deg", "0:90:45", "-o", w, "--pitches-out",
            tmp_path / "." / "w.csv", code=2)  # fmt: skip
    assert "-o" in r.stderr and "--pitches-out" in r.stderr and "name the same file" in r.stderr
    assert not w.exists()  # refused before any work


def test_config_merge_puts_fragments_in_without_editing(run, tmp_path):
    # review 5 (#15 item 5): "overlay it" had no command; a user pasted 32 tables by hand
    import tomllib

    from antenna_metrology.config import example_text, load_config

    cfg = tmp_path / "exp.toml"
    cfg.write_text(example_text("seed-psd-experiment"))
    base = load_config(cfg)
    frag = tmp_path / "beams.toml"
    beams = [
        {"name": b.name, "origin_mm": [float(v) + 1.0 for v in b.origin_mm],
         "direction": [float(v) for v in b.direction], "detector": b.detector}
        for b in base.psd.beams[:2]
    ]  # fmt: skip
    import tomli_w

    frag.write_text(tomli_w.dumps({"psd": {"beams": beams}}))
    out = tmp_path / "new.toml"
    r = run("config", "merge", cfg, frag, "-o", out)
    assert "from the fragments: psd.beams" in r.output
    merged = load_config(out)
    assert [b.name for b in merged.psd.beams] == [b["name"] for b in beams]  # replaced whole
    assert merged.psd.detectors == base.psd.detectors  # the rest kept
    assert (
        tomllib.loads(out.read_text())["telescope"] == tomllib.loads(cfg.read_text())["telescope"]
    )
    # a fragment that breaks the configuration is refused and nothing is written
    bad = tmp_path / "bad.toml"
    bad.write_text("[psd]\nnoise_um = -1\n")
    r = run("config", "merge", cfg, bad, "-o", tmp_path / "no.toml", code=2)
    assert "noise_um" in r.stderr and not (tmp_path / "no.toml").exists()
    run("config", "merge", cfg, frag, "-o", cfg, code=2)  # never over its own input
