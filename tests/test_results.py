"""antenna_metrology.results: as_dict gives plain JSON types."""

from __future__ import annotations

import json
from dataclasses import dataclass, field

import numpy as np

from antenna_metrology.results import Result


@dataclass
class _Inner(Result):
    x_mm: np.ndarray


@dataclass
class _Outer(Result):
    n: np.int64
    sigma_mm: float
    inner: _Inner
    rows: list = field(default_factory=list)
    _cache: object = None


def test_as_dict_round_trips_through_json():
    r = _Outer(np.int64(3), float("nan"), _Inner(np.array([[1.0, np.inf]])), [np.float32(0.5)])
    d = r.as_dict()
    assert d == {"n": 3, "sigma_mm": None, "inner": {"x_mm": [[1.0, None]]}, "rows": [0.5]}
    assert json.loads(json.dumps(d, allow_nan=False)) == d
    assert type(d["n"]) is int
