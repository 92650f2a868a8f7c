"""Numbers on the command line: finite, in range, plain ASCII; fuzzed argument parsing."""

from __future__ import annotations

import click
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from antenna_metrology.cli.common import Number


@pytest.mark.parametrize(
    ("text", "ok"),
    [
        ("1", True),
        ("-2.5", True),
        (".5", True),
        ("3e-4", True),
        ("1_000", False),
        ("nan", False),
        ("inf", False),
        ("-Infinity", False),
        ("0x10", False),
        ("\u0661", False),
        ("", False),
        ("1e400", False),
    ],
)
def test_number_grammar(text, ok):
    t = Number()
    if ok:
        assert t.convert(text, None, None) == float(text)
    else:
        with pytest.raises(click.BadParameter, match=r"expected a (finite )?number"):
            t.convert(text, None, None)


def test_number_range_message_names_bounds_and_unit():
    t = Number(0, 1e6, lo_open=True, unit="mm")
    assert t.convert("6000", None, None) == 6000.0
    with pytest.raises(
        click.BadParameter, match=r"expected a number > 0 mm and <= 1e\+06 mm, got '1e308'"
    ):
        t.convert("1e308", None, None)
    with pytest.raises(click.BadParameter, match="> 0 mm"):
        t.convert("0", None, None)


@pytest.fixture(scope="module")
def configs(tmp_path_factory):
    from antenna_metrology.config import write_examples

    d = tmp_path_factory.mktemp("cfg")
    write_examples(d)
    return d


@pytest.mark.parametrize(
    "args",
    [
        ["psd", "design", "--distance-mm", "nan"],
        ["psd", "design", "--distance-mm", "1e308"],
        ["psd", "design", "--noise-um", "-1"],
        ["psd", "design", "--detectors", "0"],
        [
            "psd",
            "crlb",
            "{cfg}/telescope-110m.toml",
            "--pose",
            "0,0,6000,0,0,0",
            "--noise-um",
            "nan",
        ],
        [
            "fbg",
            "simulate",
            "{cfg}/seed-fbg-lab.toml",
            "--pitch-deg",
            "0",
            "--noise-pm",
            "inf",
            "-o",
            "{cfg}/w.csv",
        ],
        [
            "fbg",
            "simulate",
            "{cfg}/seed-fbg-lab.toml",
            "--pitch-deg",
            "0",
            "--temperature-c",
            "-300",
            "-o",
            "{cfg}/w.csv",
        ],
    ],
)
def test_bad_numbers_exit_2_without_running(run, configs, args):
    r = run(*[a.format(cfg=configs) for a in args], code=2)
    assert "Traceback" not in r.output


_TEXT = st.one_of(
    st.text(alphabet="0123456789+-.,:eEnaifx _", max_size=12),
    st.sampled_from(["nan", "inf", "1e308", "-1e308", "0", "1e-320", "6000", ",", ":", "1:2:0"]),
)


@settings(
    max_examples=120,
    deadline=None,
    derandomize=True,
    suppress_health_check=[HealthCheck.function_scoped_fixture],
)
@given(pose=_TEXT, noise=_TEXT)
def test_fuzzed_crlb_arguments_never_crash(run, configs, pose, noise):
    from click.testing import CliRunner

    from antenna_metrology.cli.main import cli

    r = CliRunner().invoke(
        cli,
        [
            "psd",
            "crlb",
            str(configs / "telescope-110m.toml"),
            "--pose",
            pose,
            "--noise-um",
            noise,
            "--json",
        ],
        catch_exceptions=True,
    )
    assert r.exception is None or isinstance(r.exception, SystemExit), repr(r.exception)
    assert r.exit_code in (0, 2, 3), (r.exit_code, r.output)
