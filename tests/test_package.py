"""The package's top level: lazy names, load_config / load_example."""

from __future__ import annotations

import subprocess
import sys

import pytest

import antenna_metrology as am
from antenna_metrology.config import EXAMPLES
from antenna_metrology.errors import InputError


@pytest.mark.parametrize("name", sorted(EXAMPLES))
def test_load_example_gives_the_same_config_as_the_written_file(name, tmp_path):
    from antenna_metrology.config import write_examples

    write_examples(tmp_path)
    assert am.load_example(name) == am.load_config(tmp_path / f"{name}.toml")


def test_list_examples_names_every_loadable_example():
    names = am.list_examples()
    assert names == dict(EXAMPLES) and all(isinstance(v, str) and v for v in names.values())
    assert "telescope-110m" in names


def test_unknown_example_is_an_input_error_listing_the_choices():
    with pytest.raises(InputError, match="unknown example 'nope'; expected one of"):
        am.load_example("nope")


def test_top_level_import_is_lazy():
    code = "import sys, antenna_metrology as am; print('pydantic' in sys.modules, am.psd.__name__)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.split() == ["False", "antenna_metrology.psd"]


def test_unknown_attribute_raises_attribute_error():
    with pytest.raises(AttributeError, match="no attribute 'nope'"):
        am.nope  # noqa: B018


def test_report_modules_resolve_from_the_package():
    assert am.report.psd.plot_pose_errors.__module__ == "antenna_metrology.report.psd"
    assert callable(am.report.encoders.write_report)
    with pytest.raises(AttributeError, match="no attribute 'nope'"):
        am.report.nope  # noqa: B018


def test_numba_cache_goes_to_a_per_user_folder(tmp_path):
    import os

    pytest.importorskip("numba")
    code = "import os, antenna_metrology.psd; print(os.environ.get('NUMBA_CACHE_DIR'))"
    env = {k: v for k, v in os.environ.items() if k not in ("NUMBA_CACHE_DIR", "ANTMET_NO_NUMBA")}
    env["XDG_CACHE_HOME"] = str(tmp_path)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env)
    assert out.stdout.strip() == str(tmp_path / "antenna-metrology" / "numba"), out.stderr
    env["NUMBA_CACHE_DIR"] = str(tmp_path / "mine")  # the user's choice wins
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env)
    assert out.stdout.strip() == str(tmp_path / "mine")
