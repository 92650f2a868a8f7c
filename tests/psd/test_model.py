"""The measurement model and its analytic Jacobian."""

from __future__ import annotations

import numpy as np
import pytest

from antenna_metrology.frames import compose


def _fd_jacobian(layout, pose, sd, sb, h=1e-6):
    cols = []
    for k in range(6):
        dp = np.zeros(6)
        dp[k] = h if k < 3 else np.rad2deg(h)
        up = layout.predict(pose + dp, sd, sb)[0]
        um = layout.predict(pose - dp, sd, sb)[0]
        cols.append((up - um) / (2 * h))
    return np.stack(cols, axis=-1)


@pytest.mark.parametrize("name", ["table2", "telescope", "experiment"])
def test_jacobian_matches_finite_differences(name, request, rng):
    layout = request.getfixturevalue(name)
    sd, sb = layout.all_slots()
    for _ in range(5):
        delta = np.concatenate([rng.uniform(-2, 2, 3), rng.uniform(-3, 3, 3)])
        pose = compose(layout.body_nominal, delta)
        _, hit, _, jac = layout.predict(pose, sd, sb, jacobian=True)
        fd = _fd_jacobian(layout, pose, sd, sb)
        scale = np.nanmax(np.abs(jac))
        # central differences with h = 1e-6: truncation ~h^2 * curvature, round-off
        # ~eps * |uv| / h; both below 1e-6 relative here
        np.testing.assert_allclose(jac[hit], fd[hit], atol=1e-6 * scale, rtol=0)


def test_back_face_is_not_observed(table2):
    sd, sb = table2.all_slots()
    flipped = compose(table2.body_nominal, [0, 0, 0, 180.0, 0, 0])
    _, hit, inside, _ = table2.predict(flipped, sd, sb)
    assert hit.all() and not inside.any()
