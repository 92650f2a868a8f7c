"""Configuration loading and validation (antenna_metrology.config)."""

from __future__ import annotations

import tomllib

import numpy as np
import pytest

from antenna_metrology.config import EXAMPLES, example_text, load_config, write_examples
from antenna_metrology.errors import ConfigError

MINIMAL_PSD = """
schema_version = 1
[telescope]
name = "t"
[psd]
[[psd.detectors]]
name = "d1"
[[psd.beams]]
name = "b1"
origin_mm = [0.0, 0.0, 6000.0]
through_mm = [0.0, 0.0, 0.0]
"""


def _write(tmp_path, text, name="cfg.toml"):
    p = tmp_path / name
    p.write_text(text, encoding="utf-8")
    return p


@pytest.mark.parametrize("name", sorted(EXAMPLES))
def test_every_example_is_valid(name, tmp_path):
    cfg = load_config(_write(tmp_path, example_text(name)))
    assert cfg.telescope.name == name
    assert cfg.sections()


def test_write_examples_refuses_to_overwrite(tmp_path):
    paths = write_examples(tmp_path)
    assert sorted(p.stem for p in paths) == sorted(EXAMPLES)
    with pytest.raises(FileExistsError, match="exists already"):
        write_examples(tmp_path)
    assert write_examples(tmp_path, overwrite=True) == paths


def test_examples_carry_their_numbers():
    # The seed lab set-ups hold the papers' values, not placeholders.
    t2 = tomllib.loads(example_text("seed-psd-table2"))
    assert [b["origin_mm"] for b in t2["psd"]["beams"]] == [
        [-300.0, -200.0, 6000.0],
        [300.0, -200.0, 6000.0],
        [0.0, 200.0, 6000.0],
    ]  # Table 2
    fbg = load_config_text(example_text("seed-fbg-lab")).fbg
    assert fbg is not None
    assert fbg.material.youngs_modulus_mpa == 73000.0
    lengths = [np.linalg.norm(np.subtract(leg.end_mm, leg.base_mm)) for leg in fbg.legs]
    assert all(abs(n - 1000.0) < 1e-3 for n in lengths)  # 1000 mm legs
    assert all(leg.radius_mm == 10.0 for leg in fbg.legs)  # 20 mm diameter
    # Table 1 (six per leg) plus two redundant gratings per leg (issue 10)
    assert len(fbg.sensors) == 32 and fbg.twin.payload_mass_kg == 37.5
    table1 = [s for s in fbg.sensors if s.name[-2:] not in ("-g", "-h")]  # not the redundant
    placement = sorted({(s.x_frac, s.theta_deg, s.beta_deg) for s in table1})
    assert placement == sorted(
        [(0.2, -120, 0), (0.2, 0, 0), (0.2, 120, 0), (0.8, -120, 0), (0.8, 0, 45), (0.8, 120, 0)]
    )  # Table 1
    enc = load_config_text(example_text("seed-elevation-lab")).encoders
    assert enc is not None and (enc.gears.elevation_teeth, enc.gears.driving_teeth) == (198, 38)
    assert enc.d is not None and enc.d.scale_radius_mm == 71.5
    assert enc.d.line_pitch_um == 1.0  # 2 pi 71.5e3 counts per turn: tests/encoders


def load_config_text(text):
    from antenna_metrology.config import parse_config

    return parse_config(tomllib.loads(text))


# Each case: an edit of a valid file, and the words the error must contain
# (file name, the table/key path, and what was expected).
BAD = {
    "unknown key": (
        MINIMAL_PSD.replace('name = "d1"', 'name = "d1"\nsize = [1, 1]'),
        ["[psd.detectors[0].size]", "unknown key"],
    ),
    "missing key": (
        MINIMAL_PSD.replace("origin_mm = [0.0, 0.0, 6000.0]\n", ""),
        ["[psd.beams[0].origin_mm]", "required key is missing"],
    ),
    "wrong type": (
        MINIMAL_PSD.replace('name = "d1"', 'name = "d1"\nnoise_um = "small"'),
        ["[psd.detectors[0].noise_um]", "valid number", "'small'"],
    ),
    "negative noise": (
        MINIMAL_PSD.replace('name = "d1"', 'name = "d1"\nnoise_um = -1.0'),
        ["[psd.detectors[0].noise_um]", "greater than or equal to 0"],
    ),
    "wrong length vector": (
        MINIMAL_PSD.replace("origin_mm = [0.0, 0.0, 6000.0]", "origin_mm = [0.0, 6000.0]"),
        ["[psd.beams[0].origin_mm]", "too few items: expected at least 3"],
    ),
    "both direction and through": (
        MINIMAL_PSD.replace(
            "through_mm = [0.0, 0.0, 0.0]",
            "through_mm = [0.0, 0.0, 0.0]\ndirection = [0.0, 0.0, -1.0]",
        ),
        ["[psd.beams[0]]", "exactly one of 'direction' or 'through_mm'"],
    ),
    "unknown detector reference": (
        MINIMAL_PSD.replace(
            "through_mm = [0.0, 0.0, 0.0]", 'through_mm = [0.0, 0.0, 0.0]\ndetector = "nope"'
        ),
        ["[psd]", "detector 'nope' is not one of ['d1']"],
    ),
    "duplicate names": (
        MINIMAL_PSD + '[[psd.detectors]]\nname = "d1"\n',
        ["[psd]", "duplicate detector name 'd1'"],
    ),
    "bad literal": (
        MINIMAL_PSD.replace('name = "d1"', 'name = "d1"\nreadout = "camera"'),
        ["[psd.detectors[0].readout]", "expected 'lateral-effect' or 'imaging'"],
    ),
    "no section": ('[telescope]\nname = "t"\n', ["no section"]),
    "bad schema version": (
        MINIMAL_PSD.replace("schema_version = 1", "schema_version = 2"),
        ["[schema_version]", "1"],
    ),
    "infinite value": (
        MINIMAL_PSD.replace("origin_mm = [0.0, 0.0, 6000.0]", "origin_mm = [0.0, 0.0, inf]"),
        ["[psd.beams[0].origin_mm[2]]", "finite"],
    ),
    "empty detector list": (
        MINIMAL_PSD.replace('[[psd.detectors]]\nname = "d1"\n', "detectors = []\n"),
        ["[psd.detectors]", "at least 1"],
    ),
    "bad name": (
        MINIMAL_PSD.replace('name = "d1"', 'name = "d 1"'),
        ["[psd.detectors[0].name]", "pattern"],
    ),
    "toml syntax": (
        MINIMAL_PSD.replace("[telescope]", "[telescope"),
        ["TOML syntax error", "line"],
    ),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_malformed_config_named_precisely(case, tmp_path):
    text, words = BAD[case]
    path = _write(tmp_path, text)
    with pytest.raises(ConfigError) as exc:
        load_config(path)
    msg = str(exc.value)
    assert str(path) in msg
    for w in words:
        assert w in msg, f"{case}: {w!r} not in {msg!r}"
    assert "Traceback" not in msg and "pydantic" not in msg.lower()


FBG_BAD = {
    "y_axis not perpendicular": (
        ("y_axis = [-0.707106781, 0.707106781, 0.0]", "y_axis = [0.0, 0.0, 1.0]"),
        ["perpendicular"],
    ),
    "sensor on unknown leg": (
        (
            'leg = "leg1"\nx_frac = 0.2\ntheta_deg = -120',
            'leg = "leg9"\nx_frac = 0.2\ntheta_deg = -120',
        ),
        ["leg 'leg9' is not one of"],
    ),
    "wavelength outside band": (
        ("band_nm = [1528.000, 1532.000]", "band_nm = [1540.000, 1542.000]"),
        ["outside 'band_nm'"],
    ),
    "E missing": (
        ("youngs_modulus_mpa = 73000.0\n", ""),
        ["[fbg.material.youngs_modulus_mpa]", "required key is missing"],
    ),
    "poisson out of range": (
        ("poisson_ratio = 0.3", "poisson_ratio = 0.7"),
        ["[fbg.material.poisson_ratio]", "less than 0.5"],
    ),
}


@pytest.mark.parametrize("case", sorted(FBG_BAD))
def test_malformed_fbg_section(case, tmp_path):
    (old, new), words = FBG_BAD[case]
    text = example_text("seed-fbg-lab")
    assert old in text, f"test edit {old!r} not found"
    path = _write(tmp_path, text.replace(old, new, 1))
    with pytest.raises(ConfigError) as exc:
        load_config(path)
    for w in words:
        assert w in str(exc.value), f"{case}: {w!r} not in {exc.value}"


def test_hexapod_nominal_outside_limits(tmp_path):
    text = example_text("seed-hexapod-lab").replace(
        "nominal = { z_mm = 200.0 }", "nominal = { z_mm = 400.0 }"
    )
    with pytest.raises(ConfigError, match=r"strut L1: nominal length .* outside limits"):
        load_config(_write(tmp_path, text))


def test_encoder_needs_one_kind(tmp_path):
    text = example_text("seed-elevation-lab").replace(
        "counts_per_rev = 8388608            # 23-bit",
        "counts_per_rev = 8388608\nline_pitch_um = 1.0",
    )
    with pytest.raises(ConfigError, match=r"\[encoders.c\] give either 'counts_per_rev'"):
        load_config(_write(tmp_path, text))


def test_missing_and_unreadable_files(tmp_path):
    with pytest.raises(ConfigError, match="no such configuration file"):
        load_config(tmp_path / "absent.toml")
    p = tmp_path / "bin.toml"
    p.write_bytes(b"\xff\xfe\x00")
    with pytest.raises(ConfigError, match="not UTF-8"):
        load_config(p)


def test_several_problems_reported_together(tmp_path):
    text = MINIMAL_PSD.replace('name = "d1"', 'name = "d1"\nnoise_um = -1\nresolution_um = -2')
    with pytest.raises(ConfigError) as exc:
        load_config(_write(tmp_path, text))
    lines = str(exc.value).splitlines()
    assert len(lines) == 2 and all(line.startswith(str(tmp_path)) for line in lines)


def test_deeply_nested_file_is_a_clean_error(tmp_path):
    # tomllib recurses per level: 1000 levels used to end in a RecursionError traceback
    p = tmp_path / "deep.toml"
    p.write_text("[telescope]\nname = 'x'\n\nweird = " + "[" * 1000 + "]" * 1000 + "\n")
    with pytest.raises(
        ConfigError, match=r"deep\.toml: line 4: arrays or inline tables nested 1000 deep"
    ):
        load_config(p)


def test_brackets_in_strings_and_comments_do_not_count(tmp_path):
    from antenna_metrology.config.loader import _nesting

    text = (
        'a = "[[[[[[[[[[[[[[[[[[[["\n'
        "b = '''{{{{{{{{{{{{{{{{{{{\n''' # [[[[[[[[[[[[[[[[[[[[\n"
        "c = [[1, 2], [3]]\n"
    )
    assert _nesting(text) == (2, 4)
    assert _nesting('s = "a\\"[[[[" \nt = [1]\n') == (1, 2)


def test_oversized_file_is_refused_before_parsing(tmp_path, monkeypatch):
    from antenna_metrology.config import loader

    monkeypatch.setattr(loader, "MAX_CONFIG_BYTES", 100)
    p = tmp_path / "big.toml"
    p.write_text("# " + "x" * 200 + "\n")
    with pytest.raises(
        ConfigError, match=r"big\.toml: 203 bytes; a configuration is at most 100 bytes"
    ):
        load_config(p)


# --------------------------------------------------------------------------- strict values


def _replace(name: str, old: str, new: str) -> str:
    text = example_text(name)
    assert old in text, old
    return text.replace(old, new, 1)


@pytest.mark.parametrize(
    ("name", "old", "new", "key", "words"),
    [
        # a string is not a number, whatever it spells
        (
            "seed-psd-table2",
            "noise_um = 1.0",
            'noise_um = "1.5"',
            "psd.detectors[0].noise_um",
            "valid number",
        ),
        # a boolean is not an integer
        (
            "seed-elevation-lab",
            "sign = 1",
            "sign = true",
            "encoders.a.sign",
            "expected an integer, got bool",
        ),
        # a float is not an integer, even a whole one, and 1e30 is no count
        (
            "seed-elevation-lab",
            "sign = 1",
            "sign = 1.0",
            "encoders.a.sign",
            "expected an integer, got float",
        ),
        # infinity is not a physical size, noise or radius
        (
            "seed-psd-table2",
            "noise_um = 1.0",
            "noise_um = inf",
            "psd.detectors[0].noise_um",
            "finite",
        ),
        (
            "seed-elevation-lab",
            "scale_radius_mm = 71.5",
            "scale_radius_mm = inf",
            "encoders.d.scale_radius_mm",
            "finite",
        ),
        (
            "seed-psd-table2",
            "noise_um = 1.0",
            "noise_um = nan",
            "psd.detectors[0].noise_um",
            "finite",
        ),
    ],
)
def test_no_coercion_and_no_infinity(tmp_path, name, old, new, key, words):
    p = _write(tmp_path, _replace(name, old, new))
    with pytest.raises(ConfigError) as exc:
        load_config(p)
    lines = [line for line in str(exc.value).splitlines() if f"[{key}]" in line]
    assert lines, str(exc.value)
    assert any(words in line for line in lines), lines


def test_big_integer_is_not_taken_for_a_count(tmp_path):
    text = _replace("seed-elevation-lab", "sign = 1\n", "sign = 1\nzero_offset_counts = 1e30\n")
    with pytest.raises(
        ConfigError, match=r"\[encoders\.a\.zero_offset_counts\] expected a valid integer"
    ):
        load_config(_write(tmp_path, text))


def test_toml_dates_are_refused_with_their_key(tmp_path):
    text = MINIMAL_PSD.replace('name = "t"', "name = 1979-05-27")
    with pytest.raises(
        ConfigError,
        match=r"\[telescope\.name\] got the TOML date/time 1979-05-27, which no key of a "
        r"configuration takes: write the number, or quote the text",
    ):
        load_config(_write(tmp_path, text))


def test_leg_perpendicularity_check_survives_huge_components(tmp_path):
    import re

    # [1e200]*3 used to overflow the dot product to inf/inf = nan, and nan > 1e-6 is False
    text = re.sub(
        r"y_axis = \[[^\]]*\]",
        "y_axis = [1e200, 1e200, 1e200]",
        example_text("seed-fbg-lab"),
        count=1,
    )
    with pytest.raises(ConfigError, match=r"\[fbg\.legs\[0\]\] 'y_axis' must be perpendicular"):
        load_config(_write(tmp_path, text))
    # a genuinely perpendicular huge axis is fine: only the direction matters
    leg0 = tomllib.loads(example_text("seed-fbg-lab"))["fbg"]["legs"][0]
    y = [1e200 * c for c in leg0["y_axis"]]
    text = re.sub(r"y_axis = \[[^\]]*\]", f"y_axis = {y}", example_text("seed-fbg-lab"), count=1)
    assert load_config(_write(tmp_path, text)).fbg.legs[0].y_axis[0] == y[0]


def test_a_byte_order_mark_is_accepted_as_in_csv(tmp_path):
    # review of issue 11: a BOM (Windows editors) gave "TOML syntax error: invalid statement"
    plain, bom = tmp_path / "a.toml", tmp_path / "b.toml"
    plain.write_text(example_text("seed-psd-table2"), encoding="utf-8")
    bom.write_bytes(b"\xef\xbb\xbf" + plain.read_bytes())
    assert load_config(bom).psd == load_config(plain).psd
