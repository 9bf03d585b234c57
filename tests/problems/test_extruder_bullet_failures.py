"""Bullet fiber simulator: closed curves lay, contacts stay bounded, and each failure names its cause.

Short prints (a closed ellipse of perimeter 1, a line of 0.3), each a second or two; the failures
are injected with tiny limits.
"""

import numpy as np
import pytest

pytest.importorskip("pybullet")

from amorsyn.problems.extruder_path import bullet
from amorsyn.problems.extruder_path.bullet import (
    FAILURE_CAUSES,
    BulletNoBondError,
    BulletNonFiniteError,
    BulletParams,
    BulletPileUpError,
    BulletSimulationError,
    BulletTimeLimitError,
    BulletWallClockError,
    bullet_material,
    lay_fiber_bullet,
)
from amorsyn.problems.extruder_path.geometry import chamfer_distance
from amorsyn.problems.extruder_path.leash import lay_fiber
from amorsyn.problems.extruder_path.materials import material

PARAMS = bullet_material("carbon-fiber")


def ellipse(perimeter=1.0, aspect=1.7, points=200):
    """A closed ellipse from the end of its long axis (its tightest bend), spaced like ``plan``'s paths."""
    t = np.linspace(0.0, 2 * np.pi, points)
    loop = np.stack([aspect * np.cos(t), np.sin(t)], axis=1)
    loop *= perimeter / np.hypot(*np.diff(loop, axis=0).T).sum()
    return loop - loop[0]


def line(length=0.3, points=31):
    return np.stack([np.linspace(0.0, length, points), np.zeros(points)], axis=1)


def test_closed_ellipse_is_laid_round_to_its_start():
    stats: dict = {}
    laid = lay_fiber_bullet(ellipse(), PARAMS, stats=stats)
    assert not laid.ran_out_of_fiber  # the nozzle went all the way round and the fiber was cut
    assert stats["live_links_max"] <= 24
    # As the leash lays it: 0.80 of fiber (the nozzle's lag is never laid), ending 0.01 from
    # the start, within 0.01 (Chamfer) of the leash fiber.
    leash = lay_fiber(ellipse(), material("carbon-fiber"))
    length = np.hypot(*np.diff(laid.fiber, axis=0).T).sum()
    assert abs(length - np.hypot(*np.diff(leash.fiber, axis=0).T).sum()) < 0.05
    assert np.hypot(*laid.fiber[-1]) < 0.04
    assert chamfer_distance(laid.fiber, leash.fiber) < 0.01


def test_contact_forces_stay_near_the_fibers_weight():
    """The oldest live link hangs on the fixed base: a bed contact there used to build up normal
    impulses of 1e7 link weights (and now and then blow the chain apart)."""
    pb = bullet.import_pybullet()
    world = bullet._FiberWorld(pb, PARAMS, bullet._Nozzle(line(1.0, 101)))
    peak = 0.0
    try:
        while world.steps < 900:  # links retire from about step 700
            world.step()
            contacts = world.sim.getContactPoints(bodyA=world.body)
            peak = max([peak] + [c[9] for c in contacts])
        assert world.first > 0  # the base has moved on at least once
    finally:
        world.sim.close()
    weight = PARAMS.link_mass * PARAMS.gravity
    assert peak < 100 * weight


def assert_says(error: BulletSimulationError, cause: str, *words: str) -> None:
    message = str(error)
    assert error.cause == cause and cause in FAILURE_CAUSES
    assert "simulated time" in message and "live links" in message  # the run's figures
    for word in words:
        assert word in message, message


def test_time_limit_says_so():
    with pytest.raises(BulletTimeLimitError) as caught:
        lay_fiber_bullet(line(), BulletParams(time_limit=1.0))
    assert_says(caught.value, "time_limit", "time limit of 1 s", "time_limit", "--simulator leash")


def test_wall_clock_limit_says_so():
    with pytest.raises(BulletWallClockError) as caught:
        lay_fiber_bullet(line(), BulletParams(wall_time_limit=1e-9))
    assert_says(caught.value, "wall_clock", "wall-clock limit", "wall_time_limit", "--simulator leash")


def test_pile_up_says_so():
    # Links that must stop dead never bond, so the fiber fed out piles up at the nozzle.
    with pytest.raises(BulletPileUpError) as caught:
        lay_fiber_bullet(line(), BulletParams(bond_speed=1e-12))
    assert_says(caught.value, "pile_up", "piled up", "more than 31 live links", "--simulator leash")


def test_non_finite_states_say_so(monkeypatch):
    states = bullet._FiberWorld._link_states

    def poisoned(self, count):
        pos, quat, lin, ang = states(self, count)
        if self.steps >= 50:
            pos = pos * np.nan
        return pos, quat, lin, ang

    monkeypatch.setattr(bullet._FiberWorld, "_link_states", poisoned)
    with pytest.raises(BulletNonFiniteError) as caught:
        lay_fiber_bullet(line(), PARAMS)
    assert_says(caught.value, "non_finite", "non-finite", "time_step")


def test_nothing_bonded_says_so(monkeypatch):
    laid = bullet._FiberWorld.laid_fiber

    def empty(self):
        fiber = laid(self)
        return type(fiber)(fiber.extruder[:1], fiber.fiber[:1], fiber.extruder_arclength[:1], True)

    monkeypatch.setattr(bullet._FiberWorld, "laid_fiber", empty)
    with pytest.raises(BulletNoBondError) as caught:
        lay_fiber_bullet(line(0.05, 6), PARAMS)
    assert_says(caught.value, "no_bond", "no fiber bonded", "lengthen")


def test_plan_names_the_path_and_the_engines_cause(monkeypatch):
    """The planner lays one failing path strictly, so the user reads Bullet's cause, not a NaN."""
    from amorsyn.applications.printing.plan import laid_fiber
    from amorsyn.problems.extruder_path.problem import ExtruderPath

    monkeypatch.setattr(bullet, "bullet_material", lambda name: BulletParams(bond_speed=1e-12))
    problem = ExtruderPath(simulator="bullet")
    with pytest.raises(ValueError, match=r"could not lay the planned fiber of path 'p': .*piled up.*--simulator leash"):
        laid_fiber(problem, line(), "the planned fiber of path 'p'")
