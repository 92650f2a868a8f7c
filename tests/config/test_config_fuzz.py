"""Fuzzing the configuration loader: a mutated example loads or fails with one ConfigError.

Each bundled example is damaged (bytes flipped, lines lost or repeated, values
replaced by awkward TOML: huge integers, infinities, strings, booleans, dates,
deep arrays); ``load_config`` must return a configuration or raise
:class:`ConfigError` whose every line names the file, never anything else. An
accepted configuration must also compile in every chain's ``from_config`` or be
refused there with an ``InputError`` (a valid-looking file that crashes a chain
is a bug of the schema).
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from antenna_metrology.config import EXAMPLES, example_text, load_config
from antenna_metrology.errors import ConfigError, InputError

AWKWARD_VALUES = (
    "inf",
    "-inf",
    "nan",
    "1e309",
    "0",
    "-1",
    "99999999999999999999999",
    '"1.5"',
    "true",
    "1979-05-27",
    "[]",
    "[[[[1]]]]",
    "{}",
    '""',
    "1e-320",
    "[1e200, 1e200, 1e200]",
)


def _mutate(text: str, rng: np.random.Generator) -> bytes:
    lines = text.split("\n")
    for _ in range(int(rng.integers(1, 4))):
        op = int(rng.integers(0, 4))
        k = int(rng.integers(0, len(lines)))
        if op == 0 and "=" in lines[k]:
            key = lines[k].split("=", 1)[0]
            lines[k] = f"{key}= {AWKWARD_VALUES[int(rng.integers(0, len(AWKWARD_VALUES)))]}"
        elif op == 1:
            del lines[k]
        elif op == 2:
            lines.insert(k, lines[k])
        else:
            b = bytearray("\n".join(lines).encode())
            i = int(rng.integers(0, len(b)))
            b[i] ^= 1 << int(rng.integers(0, 8))
            lines = b.decode("utf-8", "replace").split("\n")
    return "\n".join(lines).encode("utf-8")


def _compile_all(cfg) -> None:
    from antenna_metrology import encoders, fbg, hexapod, psd

    builders = {
        "psd": [psd.Layout.from_config],
        "fbg": [fbg.SensorModel.from_config, fbg.PlatformModel.from_config],
        "hexapod": [hexapod.Hexapod.from_config],
        "encoders": [encoders.EncoderSet.from_config],
    }
    for name, fns in builders.items():
        section = getattr(cfg, name)
        if section is None:
            continue
        for fn in fns:
            try:
                fn(section)
            except InputError:
                pass


@pytest.mark.parametrize("name", sorted(EXAMPLES))
@settings(
    max_examples=25,
    deadline=None,
    derandomize=True,
    suppress_health_check=[HealthCheck.function_scoped_fixture],
)
@given(seed=st.integers(0, 2**32 - 1))
def test_mutated_example_loads_or_fails_cleanly(name, seed, tmp_path):
    p = tmp_path / f"{name}.toml"
    p.write_bytes(_mutate(example_text(name), np.random.default_rng(seed)))
    try:
        cfg = load_config(p)
    except ConfigError as exc:
        lines = str(exc).splitlines()
        assert lines and all(line.startswith(str(p)) for line in lines), str(exc)
        return
    _compile_all(cfg)
