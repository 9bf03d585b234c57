"""The Bullet-vs-leash cross-check and the leash fitted to Bullet fibers (one short Bullet print)."""

import numpy as np
import pytest

pytest.importorskip("pybullet")

from amorsyn.applications.printing.crosscheck import chamfer, cross_check, fit_leash_to_bullet
from amorsyn.problems.extruder_path.bullet import bullet_material, lay_fiber_bullet
from amorsyn.problems.extruder_path.leash import LeashParams

PARAMS = bullet_material("carbon-fiber")


def l_path():
    leg = np.linspace(0.0, 0.6, 61)
    first = np.stack([leg, np.zeros_like(leg)], axis=1)
    second = np.stack([np.full(60, 0.6), leg[1:]], axis=1)
    return np.concatenate([first, second])


@pytest.fixture(scope="module")
def laid_l():
    return lay_fiber_bullet(l_path() + [0.3, -0.2], PARAMS)


def test_cross_check_and_leash_fit(laid_l):
    path = l_path() + [0.3, -0.2]
    fibers = [laid_l]
    report = cross_check([path], PARAMS, LeashParams(0.15, 0.05), bullet_fibers=fibers)
    assert report["failed"] == 0 and np.isfinite(report["chamfer"]).all()
    assert report["mean_bullet_deformation"] > 0.005  # the corner cut shows up
    fitted = fit_leash_to_bullet([path], PARAMS, bullet_fibers=fibers)
    fit = cross_check([path], PARAMS, fitted, bullet_fibers=fibers)["mean_chamfer"]
    # The fitted leash is closer to the Bullet fiber than laying the fiber on the path.
    unsmoothed = cross_check([path], PARAMS, LeashParams(0.0), bullet_fibers=fibers)
    assert fit < 0.5 * unsmoothed["mean_chamfer"]
    assert chamfer(laid_l.fiber, laid_l.fiber) == 0.0
