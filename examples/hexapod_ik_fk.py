"""Hexapod inverse and forward kinematics round trip (Zhao et al. 2019, Appendix A).

On the bundled lab hexapod (``seed-hexapod-lab``): a grid of subreflector poses
within half the workspace of each DOF (5 values per DOF, 15 625 poses), strut
lengths by IK (``L_i = |t + R P_i - B_i|``), poses back by FK (Newton-Raphson,
batched), compared with the grid within round-off. The bound is linear error
propagation through the Jacobian: a pose error ``dx`` changes the lengths by
``J dx``, so ``|dx| <= ||J^-1||_2 |dL|`` with ``|dL| <= sqrt(6) (residual + 8 eps L)``
(FK's own residual plus the float round-off of six lengths of size L); the
translation (mm) and the rotation (rad) are both parts of ``dx``. Then a sweep
about z is commanded with limits checked, and the strut lengths plotted.

Run: ``python examples/hexapod_ik_fk.py [OUTDIR]`` (writes ``hexapod_ik_fk.png``).
"""

from __future__ import annotations

import itertools
import sys
from pathlib import Path

import numpy as np

import antenna_metrology as am
from antenna_metrology import hexapod
from antenna_metrology.report.hexapod import plot_strut_lengths
from antenna_metrology.testing import assert_pose_close


def main(outdir: Path) -> dict:
    outdir.mkdir(parents=True, exist_ok=True)
    hx = hexapod.Hexapod.from_config(am.load_example("seed-hexapod-lab").hexapod)
    ws = hexapod.workspace(hx)
    axes = [np.linspace(0.5 * lo, 0.5 * hi, 5) for lo, hi in ws.ranges.values()]
    delta = np.array(list(itertools.product(*axes)))  # (15625, 6) displacements
    poses = hx.pose_from_displacement(delta)
    lengths = hx.lengths(poses)  # IK, (n, 6) mm
    fk = hx.forward(lengths)  # FK from the nominal pose
    if not fk.converged.all():
        raise SystemExit(f"FK did not converge for {int((~fk.converged).sum())} poses")

    # linear propagation of the length mismatch through the Jacobian
    j_inv_norm = 1.0 / np.linalg.svd(hx.jacobian(fk.subreflector2platform), compute_uv=False)[:, -1]
    eps = np.finfo(float).eps
    d_l = np.sqrt(6) * (fk.residual_mm + 8 * eps * lengths.max(-1))
    bound = float((j_inv_norm * d_l).max())  # mm and rad
    try:
        assert_pose_close(
            fk.subreflector2platform, poses, atol_mm=bound, atol_deg=float(np.rad2deg(bound))
        )
    except AssertionError as exc:
        raise SystemExit(f"IK -> FK round trip beyond round-off ({bound:.2e}):\n{exc}") from None
    err_mm = np.abs(fk.subreflector2platform[:, :3] - poses[:, :3]).max()

    # a sweep about z through the workspace, each pose a checked command
    rz = np.linspace(1.2 * ws["rz_deg"][0], 1.2 * ws["rz_deg"][1], 121)
    cmds = [hx.command([0, 0, 0, 0, 0, a], relative=True) for a in rz]
    sent = np.array([c.ok for c in cmds])
    fig = plot_strut_lengths(
        np.array([c.requested_lengths_mm for c in cmds]),
        hx,
        x=rz,
        xlabel="rotation about z, rz (deg)",
        title=f"lab hexapod: strut lengths about z ({int(sent.sum())} of {rz.size} within limits)",
    )
    fig.savefig(outdir / "hexapod_ik_fk.png", dpi=100)
    summary = {
        "poses": int(poses.shape[0]),
        "max_iterations": int(fk.iterations.max()),
        "max_translation_error_mm": float(err_mm),
        "round_off_bound": bound,
        "rz_sent_deg": (float(rz[sent].min()), float(rz[sent].max())),
    }
    print(
        f"{summary['poses']} poses: IK -> FK within {err_mm:.1e} mm (round-off bound "
        f"{bound:.1e}), at most {summary['max_iterations']} iterations; rz commands sent "
        f"within {summary['rz_sent_deg'][0]:+.1f} .. {summary['rz_sent_deg'][1]:+.1f} deg"
    )
    return summary


if __name__ == "__main__":
    main(Path(sys.argv[1]) if len(sys.argv) > 1 else Path.cwd())
