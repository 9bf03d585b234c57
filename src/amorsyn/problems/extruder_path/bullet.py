"""Bullet (pybullet) fiber-laying simulator: a second true simulator U of the extruder-path problem.

This is a rigid-body re-creation of the authors' closed Bullet "3D printing" simulator, built
from what their released configuration files reveal (world, chain, contact and feed settings). Its
source is not public, so the mechanisms below are inferred, and ``PARAM_SOURCES`` gives each
parameter's provenance. It costs seconds per print, where the leash model costs milliseconds.
It is meant for cross-checks and small datasets.

**World.** Headless (``pybullet.DIRECT``), z up, design plane = the bed's x-y plane (the
authors' world is y up with the design in x-z; only the naming differs). Gravity is 10,
Bullet's example-framework default; the authors' config does not set it.

**Fiber.** A chain of capsule links of length ``link_length``, diameter ``link_thickness`` and
mass ``link_mass``, joined end to end by ball (point-to-point) joints. The links collide with
the bed, never with each other: a self-colliding chain stalls. The chain is one
reduced-coordinate multibody with spherical joints, so the joints are exact. With separate bodies
and point-to-point constraints, Bullet's iterative solver lets the chain stretch under the feed tension, by
an amount that depends on the solver iterations.

**Bending.** Each joint carries an elastic torque -k phi, where phi is the rotation vector of a
link relative to its neighbour (k = ``spring_stiffness``, per joint, per radian; it also sets
the torsion). A relative damping torque -c omega_rel is added (c = ``spring_damping``). These
torques are applied explicitly, because pybullet offers no angular spring constraints. The two
constraint-based substitutes, force-limited constraints used as springs (the authors' Bullet
6-DoF "spring" is such a motor) and soft constraints, do not converge to the elastic statics.
An explicit spring is stable only if the time step resolves the fastest bending mode,
neighbouring links rotating in opposite directions (omega^2 = 4 k / J). So each link's
rotational inertia is raised to J = max(J_capsule, 8 k dt^2), i.e. omega dt <= 0.71.
This slows only that link-scale zigzag. The free span's own modes keep most of their speed, and
the nozzle stays far slower than transverse waves on the span. The damping is evaluated
semi-implicitly for the same mode, c_eff = c / (1 + 4 c dt / J), so it cannot destabilize.

**Bed.** A static plane. Bullet multiplies the friction coefficients of the two bodies and
caps the product at 10 (``btManifoldResult``, MAX_FRICTION). So the authors' bed friction of
100, against link friction 1, acts as 10.

**Print head and feed.** The head is kinematic. Its nozzle tip moves along the extruder path at
constant height ``head_height`` and constant speed ``speed``. The fiber inside the head runs
down a vertical feed tube: the joint spring holds the nozzle link vertical. The fiber leaves
the tube over the nozzle's lip as over a pulley. It slides out while the tension at the lip,
of any direction, exceeds the feed friction T, and is held otherwise; pushing never extrudes.

This is implemented as Coulomb friction, solved implicitly by Bullet:
- The nozzle link is pinned by a point-to-point constraint (ERP ``joint_erp``), at the point
  that has slid out so far, to a slider on a prismatic joint of the head along the tube.
- The slider's velocity motor (target 0, force limit T cos(angle between the pull and the
  tube)) is the friction.
- Each step, the slider's travel is paid out as fiber. The pin moves up the nozzle link.
- When that link has slid out, the next one takes its place.
- The links above the nozzle link are the fiber still in the head: light, and held straight
  by joint motors.

An explicit slip rule, letting fiber out at a fixed rate while the tension exceeds T, has no
converged limit: the lag depends on the chosen rate.

The authors' parameters imply T. Their fiber is dragged by friction against the head, with
head friction mu_h = 1.81 (carbon fiber) or 1.51 (Kevlar). Their initial rope lies over the
head along a horizontal feed of 0.15. So T = mu_h x the weight of that feed,
T = mu_h (feed_length / link_length) link_mass g. Per fiber weight per length w,
T / w = mu_h feed_length = 0.27 (carbon fiber) and 0.23 (Kevlar); this is the catenary length
of the free span. A limp fiber hanging from the 0.041-high nozzle under that tension would
touch down about 0.14 (carbon fiber) or 0.12 (Kevlar) behind the nozzle. These figures match
the leash presets' free lengths (0.15 / 0.12), which were chosen independently. The stiff fiber
leaving a vertical tube touches down closer: about 0.07 (carbon fiber) and 0.066 (Kevlar) on a
straight line. So a higher head friction lengthens the lag and cuts corners more, while a
stiffer fiber shortens it.

**Start.** As in the authors' initial rope, the fiber is pinned on the bed at the path start
(a free pin) and rises vertically into the nozzle directly above it.

**Bonding and retirement.** A link bonds when it has touched down and stopped: its centre is
within ``bond_height`` of its resting height and its speed is below ``bond_speed``. It bonds
together with every earlier link that has not bonded yet, since those are now held at both ends
(for example an elastic arch at the start that never touches down).

The last ``keep_bonded`` bonded links stay dynamic. At corners the tension drags the freshly
laid fiber inward: the bed friction, capped at 10, holds T only over several links. The default
of 8 is where the corner cut of an L-shaped path stops changing with more such links.

Older links are retired. The chain's fixed base moves to the far end of the retired link, and
the next link is held straight relative to the retired link's final orientation. The cost per
step therefore stays flat: the live links are bounded whatever the fiber length.

**End.** Printing stops once ``fiber_limit`` of fiber has bonded (floor(fiber_limit /
link_length) links; the authors' ``simulationLengthLimit`` is 4.35). The rest of the fiber is
cut off. If the nozzle reaches the end of the path first, the fiber is cut at the nozzle and
the free span falls onto the bed. Its links then bond with the nozzle standing at the path end.

**Pairing.** This is the same data contract as ``leash.lay_fiber``. Row 0 is (path start,
path start), the anchor. Row j >= 1 pairs two points:
- the extruder point: the nozzle position when link j - 1 bonded;
- the fiber point: that link's far end, where it finally lies.
Consecutive fiber points are ``link_length`` apart. Paths are translated to start at the origin
and back, so any start works.

**Fixed-size contract (``simulate_paths_bullet``).** Identical to ``leash.simulate_paths``.
``u[p, i]`` is the touchdown point when the nozzle is at ``paths[p, i]``, interpolated linearly
in nozzle arc length between bonding events. Before the span first goes taut (the first slip
of fiber out of the nozzle, which is the anchor's knot), it is the start point. After the last
event, it is the fiber end. A row is NaN if its input is non-finite, its path is shorter than
one link, or its simulation failed.

**Contact with the bed.** The oldest live link has no collision shape. Its rear end is the
chain's fixed base, which sits on the bed, so a contact there presses on an immovable point:
Bullet's solver lets its normal impulse grow without bound, which can blow the chain apart
within one step: the fiber runs out of the nozzle and the run fails as a pile-up. The next
link's contact holds the oldest one up.

**Failure.** A run fails (a NaN row in ``simulate_paths_bullet``) with a subclass of
``BulletSimulationError`` whose ``cause`` names why: ``time_limit`` (more than ``time_limit``
seconds of simulated time; the authors' ``simulationTimeLimit`` = 200, their "Time limit
exceeded."), ``wall_clock`` (more than ``wall_time_limit`` seconds of wall-clock time),
``pile_up`` (more live links than the chain can hold), ``non_finite`` (non-finite states) or
``no_bond``. Each message says what happened, with the simulated time, the fiber bonded, the
nozzle's place on the path and the live links, and what the user can change. A failed run never
returns a fiber. ``benchmarks/extruder_bullet_failures.py`` counts failures by cause.

**Determinism.** Each print runs in a fresh DIRECT client. The time step, the solver iterations
and the broadphase pair order are fixed. So the same path and parameters give a bit-identical
fiber within one pybullet and NumPy build and machine (NumPy picks its SIMD kernels, e.g. for
``arctan2``, by CPU, and they may round differently from the C library's).

**Cost.** A 4.35-fiber print needs several units of nozzle travel at 0.06 per second, i.e.
tens of thousands of steps of 0.005 s, so a print takes seconds. About half of a step is
Bullet's multibody step, whose cost grows with live links x (contact + pin + motor) rows x
solver iterations. The rest is Python: one state read, the spring torques, one torque call per
live link, and the nozzle update. That is about 100 NumPy calls and 25 pybullet calls per step
on arrays of one row per live link, so the per-call overhead, not the arithmetic, is what costs.
The quaternion and cross products are therefore written as whole-array operations on permuted
columns, which give the same floats as the component formulas in fewer calls
(``python benchmarks/extruder_bullet.py --baseline REV`` compares the speed and the fibers with
an earlier engine in one run; ``docs/notes/extruder-path.md`` has the figures). A faster print
needs a physics change: a time step of 0.01 instead of 0.005 halves the steps, but moves the
fibers about as far as Bullet and the fitted leash differ
(``--baseline REV --failure-cases --time-step 0.01`` measures it), so it is not the default.

**Numerical convergence.** The numerical settings (solver iterations, time step,
``keep_bonded``, ``bond_speed`` and ``bond_height``) and the print speed are chosen where the
corner cut of an L-shaped path moves with them several times less than with a physical
parameter (head friction, stiffness), so the laying is quasi-static.
"""

from __future__ import annotations

import contextlib
import ctypes
import functools
import math
import os
import sys
import threading
import time
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, fields
from types import MappingProxyType

import numpy as np

from amorsyn.errors import AmorsynError
from amorsyn.problems.extruder_path.leash import FIBER_LIMIT, LaidFiber

__all__ = [
    "BULLET_MATERIALS",
    "PARAM_SOURCES",
    "BulletParams",
    "FAILURE_CAUSES",
    "BulletNoBondError",
    "BulletNonFiniteError",
    "BulletPileUpError",
    "BulletSimulationError",
    "BulletTimeLimitError",
    "BulletWallClockError",
    "bullet_material",
    "import_pybullet",
    "lay_fiber_bullet",
    "simulate_paths_bullet",
    "touchdown_at_design_points",
]

_MISSING_PYBULLET = "the bullet simulator needs pybullet: pip install amorsyn[bullet]"
_FIBER_GROUP, _BED_GROUP = 1, 2  # collision filter bits: fiber links touch the bed only
_INERTIA_FACTOR = 8.0  # J >= 8 k dt^2 keeps the zigzag mode at omega dt <= 1 / sqrt(2)


class BulletSimulationError(AmorsynError, RuntimeError):
    """A Bullet run failed. ``cause`` names why, one of ``FAILURE_CAUSES``; the message says what
    happened, with the run's figures, and what to change. Each cause has its own subclass."""

    cause = "failed"


class BulletTimeLimitError(BulletSimulationError):
    """The run used up ``time_limit`` seconds of simulated time."""

    cause = "time_limit"


class BulletWallClockError(BulletSimulationError):
    """The run used up ``wall_time_limit`` seconds of wall-clock time."""

    cause = "wall_clock"


class BulletPileUpError(BulletSimulationError):
    """More fiber slid out of the nozzle than the chain can hold without bonding."""

    cause = "pile_up"


class BulletNonFiniteError(BulletSimulationError):
    """The simulation produced non-finite link states."""

    cause = "non_finite"


class BulletNoBondError(BulletSimulationError):
    """The run ended without a single link bonded."""

    cause = "no_bond"


FAILURE_CAUSES = tuple(
    c.cause
    for c in (BulletTimeLimitError, BulletWallClockError, BulletPileUpError, BulletNonFiniteError, BulletNoBondError)
)
"""The ``cause`` of each kind of failed run."""


@dataclass(frozen=True)
class BulletParams:
    """Parameters of the Bullet fiber-laying simulator. Lengths in bed units (1 unit ~ 10 cm).

    The defaults are the authors' carbon-fiber configuration where they gave a value, and the
    provenance of each field is in ``PARAM_SOURCES``.

    Attributes:
        spring_stiffness: bending (and torsional) stiffness k of each joint, torque per radian.
        head_friction: fiber-head friction coefficient mu_h; sets the feed tension.
        spring_damping: relative angular damping c of each joint, torque per (radian / s).
        link_length: length of one link (the fiber resolution).
        link_thickness: link diameter.
        link_mass: mass of one link.
        joint_erp: error-reduction parameter of the nozzle pin (the fiber's joints are exact).
        bed_friction: bed friction coefficient (Bullet caps the combined value at 10).
        feed_length: length of fiber lying on the head whose weight presses it against the head.
        head_height: height of the nozzle tip above the bed.
        speed: nozzle speed along the path, units per second.
        time_step: physics time step, seconds.
        gravity: gravitational acceleration.
        solver_iterations: constraint-solver iterations per step.
        fiber_limit: fiber laid per print.
        time_limit: simulated seconds before a run fails.
        wall_time_limit: wall-clock seconds before a run fails.
        keep_bonded: bonded links kept dynamic behind the touchdown before they are retired.
        bond_height: a link has touched down when its centre is within this of its resting
            height (thickness / 2).
        bond_speed: speed below which a touched-down link counts as stopped (bonded).
    """

    spring_stiffness: float = 15.2
    head_friction: float = 1.81
    spring_damping: float = 1.0
    link_length: float = 0.01
    link_thickness: float = 0.005
    link_mass: float = 1.0
    joint_erp: float = 0.8
    bed_friction: float = 100.0
    feed_length: float = 0.15
    head_height: float = 0.04125
    speed: float = 0.06
    time_step: float = 0.005
    gravity: float = 10.0
    solver_iterations: int = 10
    fiber_limit: float = FIBER_LIMIT
    time_limit: float = 200.0
    wall_time_limit: float = 600.0
    keep_bonded: int = 8
    bond_height: float = 5e-4
    bond_speed: float = 0.01

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, bool) or not isinstance(value, int | float):
                raise ValueError(f"BulletParams.{f.name} must be a number, got {value!r}")
            if not math.isfinite(value):
                raise ValueError(f"BulletParams.{f.name} must be finite, got {value!r}")
            if f.name in ("solver_iterations", "keep_bonded"):
                if int(value) != value or value < 1:
                    raise ValueError(f"BulletParams.{f.name} must be an integer >= 1")
                object.__setattr__(self, f.name, int(value))
            else:
                object.__setattr__(self, f.name, float(value))
        nonnegative = ("spring_damping", "head_friction", "bed_friction", "gravity")
        for f in fields(self):
            value = getattr(self, f.name)
            if f.name in nonnegative and value < 0:
                raise ValueError(f"BulletParams.{f.name} must be >= 0, got {value}")
            if f.name not in nonnegative and value <= 0:
                raise ValueError(f"BulletParams.{f.name} must be > 0, got {value}")
        if not self.joint_erp <= 1.0:
            raise ValueError(f"joint_erp must be in (0, 1], got {self.joint_erp}")
        if self.head_height <= self.link_thickness:
            raise ValueError("head_height must exceed link_thickness")
        if self.fiber_limit < self.link_length:
            raise ValueError("fiber_limit must be >= link_length")

    @property
    def max_links(self) -> int:
        """Links bonded before the fiber budget runs out."""
        return math.floor(self.fiber_limit / self.link_length + 1e-9)

    @property
    def feed_tension(self) -> float:
        """Tension T at which fiber slides out of the nozzle: mu_h x weight of the feed."""
        links_on_head = self.feed_length / self.link_length
        return self.head_friction * links_on_head * self.link_mass * self.gravity

    @property
    def rotational_inertia(self) -> float:
        """Inertia J of a link about each axis: the capsule's, raised for explicit springs."""
        r, length = self.link_thickness / 2.0, self.link_length
        capsule = self.link_mass * (length**2 / 12.0 + r**2 / 4.0)
        stable = _INERTIA_FACTOR * self.spring_stiffness * self.time_step**2
        return max(capsule, stable)

    @property
    def effective_damping(self) -> float:
        """Relative damping after the semi-implicit correction, c / (1 + 4 c dt / J)."""
        c = self.spring_damping
        return c / (1.0 + 4.0 * c * self.time_step / self.rotational_inertia)


PARAM_SOURCES: Mapping[str, str] = MappingProxyType(
    {
        "spring_stiffness": "authors' ropeSpringStiffness (15.2 carbon fiber, 15.0 Kevlar)",
        "head_friction": "authors' printerFrictionCoefficient (1.81 carbon fiber, 1.51 Kevlar)",
        "spring_damping": "authors' ropeSpringDamping = 1.0, used here as a viscous damper",
        "link_length": "inferred: ropeResolution's unit is unknown; 0.01 gives 'hundreds' of "
        "points per 4.35 print, as the paper says, and matches the leash element",
        "link_thickness": "authors' ropeBodyHeight",
        "link_mass": "authors' ropeIndividualMass",
        "joint_erp": "authors' ropeP2PERP (applied to the nozzle pin)",
        "bed_friction": "authors' groundFrictionCoefficient (Bullet caps the product at 10)",
        "feed_length": "authors' initial rope: 0.15 horizontal run over the head",
        "head_height": "authors' simulationInitHeightThreshold = printerOriginY - printerHeight / 2 = 0.055 - 0.01375",
        "speed": "authors' simulationPrintingSpeed",
        "time_step": "authors' simulationTimeStepSize",
        "gravity": "inferred: Bullet example-framework default (not in the authors' config)",
        "solver_iterations": "inferred: Bullet's default (btContactSolverInfo); the fiber's "
        "joints are exact, so only contacts and the nozzle pin are iterated",
        "fiber_limit": "authors' simulationLengthLimit",
        "time_limit": "authors' simulationTimeLimit",
        "wall_time_limit": "numerical safeguard against a hung run; far above the 10-120 s a print "
        "takes, so a busy machine (runs of 115 s seen on a loaded 2-core machine) does not fail prints",
        "keep_bonded": "numerical: bonded links kept dynamic, so fresh fiber can be dragged at "
        "corners; the corner cut converges by about 8 (see the module docstring)",
        "bond_height": "numerical: 'touched down' threshold (the authors' stop threshold is "
        "1e-4; a link pressed up by the incoming span sits a little higher)",
        "bond_speed": "numerical: 'stopped' threshold for bonding",
    }
)
"""Where each ``BulletParams`` value comes from."""

BULLET_MATERIALS: Mapping[str, BulletParams] = MappingProxyType(
    {
        "carbon-fiber": BulletParams(spring_stiffness=15.2, head_friction=1.81),
        "kevlar": BulletParams(spring_stiffness=15.0, head_friction=1.51),
    }
)
"""The authors' two calibrated Bullet settings; every other field is shared (see above)."""


def bullet_material(name: str) -> BulletParams:
    """Return a Bullet preset by name (``"carbon-fiber"`` or ``"kevlar"``).

    Raises:
        ValueError: if the name is unknown.
    """
    try:
        return BULLET_MATERIALS[name]
    except KeyError:
        known = ", ".join(sorted(BULLET_MATERIALS))
        raise ValueError(f"unknown material {name!r}; known: {known}") from None


# ---- pybullet access ----------------------------------------------------------------------------


_QUIET_LOCK = threading.Lock()
_quiet_state = {"depth": 0, "saved": None}  # fds 1 and 2 are process-wide: count the users


@contextlib.contextmanager
def _quiet_output() -> Iterator[None]:
    """Send the process's C-level stdout and stderr (fds 1, 2) to /dev/null.

    pybullet prints its build banner and warnings from C, which ``contextlib.redirect_stdout``
    does not catch (depending on the build, on stdout or on stderr). Nested or concurrent
    uses share one redirection, restored when the last one exits.
    """
    with _QUIET_LOCK:
        if _quiet_state["depth"] == 0:
            _quiet_state["saved"] = _redirect_to_devnull()
        _quiet_state["depth"] += 1
    try:
        yield
    finally:
        with _QUIET_LOCK:
            _quiet_state["depth"] -= 1
            if _quiet_state["depth"] == 0:
                _restore(_quiet_state["saved"])
                _quiet_state["saved"] = None


def _redirect_to_devnull() -> list[int] | None:
    with contextlib.suppress(Exception):
        sys.stdout.flush()
        sys.stderr.flush()
    try:
        saved = [os.dup(1), os.dup(2)]
    except OSError:  # no usable fds (e.g. closed): nothing to protect
        return None
    devnull = os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, 1)
    os.dup2(devnull, 2)
    os.close(devnull)
    return saved


def _restore(saved: list[int] | None) -> None:
    if saved is None:
        return
    # C stdio buffers output to pipes and files: flush it while it still goes nowhere.
    with contextlib.suppress(Exception):
        ctypes.CDLL(None).fflush(None)
    for fd, copy in zip((1, 2), saved, strict=True):
        os.dup2(copy, fd)
        os.close(copy)


def import_pybullet():
    """Import pybullet without its build banner on stdout or stderr.

    Returns:
        The ``pybullet`` module.

    Raises:
        ImportError: with an install hint if pybullet is missing.
    """
    if sys.modules.get("pybullet") is not None:
        return sys.modules["pybullet"]
    try:
        with _quiet_output():
            import pybullet
    except ImportError:
        raise ImportError(_MISSING_PYBULLET) from None
    return pybullet


class _Client:
    """One DIRECT physics client; attribute access binds ``physicsClientId``."""

    def __init__(self, pb):
        self._pb = pb
        self.id = pb.connect(pb.DIRECT)

    def __getattr__(self, name: str):
        fn = functools.partial(getattr(self._pb, name), physicsClientId=self.id)
        setattr(self, name, fn)  # cache: later lookups skip __getattr__
        return fn

    def close(self) -> None:
        self._pb.disconnect(physicsClientId=self.id)


# ---- quaternions (pybullet order x, y, z, w) ------------------------------------------------------

_IDENTITY = (0.0, 0.0, 0.0, 1.0)


# The products below are written as whole-array operations on permuted columns: on the 15-20
# links of a step, NumPy's per-call overhead dominates, so fewer, larger calls are faster. Each
# element is still computed by the same IEEE operations in the same order as the textbook
# formulas (a + (-b) == a - b and (-a) b == -(a b) exactly), so results are bit-identical.
# ``take`` with index arrays is the cheapest column permutation (fancy indexing costs twice as much).
_QMUL_PERM = (np.array([3, 2, 1, 0]), np.array([2, 3, 0, 1]), np.array([1, 0, 3, 2]))  # b's columns under ax, ay, az
_QMUL_SIGN = (np.array([1.0, -1.0, 1.0, -1.0]), np.array([1.0, 1.0, -1.0, -1.0]), np.array([-1.0, 1.0, 1.0, -1.0]))
_NEXT, _AFTER = np.array([1, 2, 0]), np.array([2, 0, 1])  # cyclic column shifts for cross products


def _qmul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton products a b, `(k, 4)`.

    Component by component: x = aw bx + ax bw + ay bz - az by, y = aw by - ax bz + ay bw + az bx,
    z = aw bz + ax by - ay bx + az bw, w = aw bw - ax bx - ay by - az bz.
    """
    out = a[:, 3:] * b
    for col in range(3):
        out += a[:, col : col + 1] * (b.take(_QMUL_PERM[col], 1) * _QMUL_SIGN[col])
    return out


def _qconj_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``_qmul(_qconj(a), b)``, bit for bit, without forming the conjugate."""
    out = a[:, 3:] * b
    for col in range(3):
        out -= a[:, col : col + 1] * (b.take(_QMUL_PERM[col], 1) * _QMUL_SIGN[col])
    return out


def _qconj(q: np.ndarray) -> np.ndarray:
    return q * np.array([-1.0, -1.0, -1.0, 1.0])


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise cross products of `(k, 3)` arrays (``np.cross`` is slow on small arrays)."""
    return a.take(_NEXT, 1) * b.take(_AFTER, 1) - a.take(_AFTER, 1) * b.take(_NEXT, 1)


def _qrotate(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Vectors v `(k, 3)` rotated by unit quaternions q `(k, 4)`."""
    u, w = q[:, :3], q[:, 3:]
    t = 2.0 * _cross(u, v)
    return v + w * t + _cross(u, t)


def _qaxis(q: np.ndarray) -> np.ndarray:
    """The rotated z axis of unit quaternions, `(k, 3)`: the links' fiber direction."""
    x, y, z, w = q.T
    return np.stack([2 * (x * z + y * w), 2 * (y * z - x * w), 1 - 2 * (x * x + y * y)], -1)


def _qaxis_one(q: Sequence[float]) -> np.ndarray:
    """``_qaxis`` of one quaternion, `(3,)`, in Python floats (the same IEEE operations)."""
    x, y, z, w = q
    return np.array([2 * (x * z + y * w), 2 * (y * z - x * w), 1 - 2 * (x * x + y * y)])


def _quat_from_z(direction: np.ndarray) -> np.ndarray:
    """The shortest rotation taking +z to a unit vector, `(4,)`."""
    x, y, z = direction
    if z < -1.0 + 1e-9:  # opposite to +z: any half turn about a horizontal axis
        return np.array([1.0, 0.0, 0.0, 0.0])
    q = np.array([-y, x, 0.0, 1.0 + z])
    return q / math.sqrt(q.dot(q))  # np.linalg.norm's own sum, without its overhead


def _rotvec(q: np.ndarray) -> np.ndarray:
    """Rotation vectors (axis x angle, angle in [0, pi]) of unit quaternions, `(k, 3)`."""
    q = q * np.sign(q[:, 3:] + 0.5 * (q[:, 3:] == 0.0))  # w >= 0: the short way round
    v = q[:, :3]
    sin_half = np.sqrt((v * v).sum(axis=1))
    # angle / sin(angle / 2) -> 2 as the angle -> 0.
    safe = np.maximum(sin_half, 1e-300)
    scale = np.where(sin_half > 1e-12, 2.0 * np.arctan2(sin_half, q[:, 3]) / safe, 2.0)
    return v * scale[:, None]


# ---- the simulation -----------------------------------------------------------------------------

# pybullet's multi-joint calls carry at most 128 coordinates (a spherical joint has 4).
_JOINTS_PER_CALL = 24
# and joint resets silently fail beyond 31 spherical joints of one body.
_MAX_CHAIN = 31
# Reserve links kept above the nozzle. The multibody solver's cost grows with links x rows, so
# the reserve stays small: refilled by a rebuild when empty, trimmed when too large.
_RESERVE_START, _RESERVE_REFILL, _RESERVE_MAX = 16, 4, 8
_RESERVE_MASS = 1e-3  # fraction of a link's mass and inertia
_RESERVE_MOTOR_FORCE = 50.0  # far above what the light reserve needs
_PIN_CLEARANCE = 1e-4  # the start pin's height above a resting link (authors' stop margin)
# The nozzle's slider weighs one link: a much lighter one keeps the pin from converging (it
# drifts under the feed tension).
_SLIDER_MASS_LINKS = 1.0
_PIN_MAX_FORCE = 1e9
_INNER_ITERATIONS = 3  # extra solver sweeps over the pin and motors (not the contacts)


def _chunks(indices: Sequence[int]) -> Iterator[list[int]]:
    indices = list(indices)
    for lo in range(0, len(indices), _JOINTS_PER_CALL):
        yield indices[lo : lo + _JOINTS_PER_CALL]


class _Nozzle:
    """The nozzle's plan-view position at arc length sigma along an origin-based path."""

    def __init__(self, path: np.ndarray):
        self.path = path
        self.cum = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(path, axis=0).T))])
        self.length = float(self.cum[-1])
        # Contiguous columns: np.interp would copy a strided column at every call.
        self.xs, self.ys = path[:, 0].copy(), path[:, 1].copy()

    def at(self, sigma: float) -> np.ndarray:
        return np.array([np.interp(sigma, self.cum, self.xs), np.interp(sigma, self.cum, self.ys)])


@dataclass(frozen=True, eq=False)
class _State:
    """World state of links 0..top, in fiber order."""

    pos: np.ndarray  # (k, 3) centres of mass
    quat: np.ndarray  # (k, 4); each link's local z runs along the fiber, toward the nozzle
    lin: np.ndarray  # (k, 3) linear velocities
    ang: np.ndarray  # (k, 3) angular velocities
    bend: np.ndarray  # (k, 3) rotation vector of each link relative to its parent, world frame
    bend_rate: np.ndarray  # (k, 3) angular velocity relative to the parent, world frame


class _FiberWorld:
    """The pybullet scene of one print and its stepping loop.

    The fiber is one fixed-base multibody: a chain of spherical joints whose base sits at the
    rear end of the oldest live link. Link ``top`` is pinned in the nozzle. The links beyond
    it are the reserve. Pulling fiber out moves the pin one link up. Retiring the oldest
    link shifts every joint state down by one index and moves the base forward. So the chain
    is rebuilt only to refill or trim the reserve, and once, without the reserve, at the cut.
    """

    def __init__(self, pb, params: BulletParams, nozzle: _Nozzle):
        self.pb, self.p, self.nozzle = pb, params, nozzle
        self.sim = sim = _Client(pb)
        sim.setGravity(0.0, 0.0, -params.gravity)
        sim.setTimeStep(params.time_step)
        sim.setPhysicsEngineParameter(
            numSolverIterations=params.solver_iterations,
            numNonContactInnerIterations=_INNER_ITERATIONS,
            erp=params.joint_erp,
            deterministicOverlappingPairs=1,
        )
        self.half = params.link_length / 2.0
        self.max_links = params.max_links  # read every step: the property costs more than the test
        self.radius = params.link_thickness / 2.0
        # Collision shapes are placed in the link frame, which sits at the link's rear end.
        self.shape = sim.createCollisionShape(
            pb.GEOM_CAPSULE,
            radius=self.radius,
            height=params.link_length,
            collisionFramePosition=[0.0, 0.0, self.half],
        )
        bed = sim.createMultiBody(0.0, sim.createCollisionShape(pb.GEOM_PLANE))
        sim.changeDynamics(bed, -1, lateralFriction=params.bed_friction)
        sim.setCollisionFilterGroupMask(bed, -1, _BED_GROUP, _FIBER_GROUP)
        self.head = self._build_head()

        self.body = -1  # the fiber multibody
        self.size = 0  # its links
        self.top = 0  # index of the nozzle link
        self.pin: int | None = None
        self.slid = 0.0  # length of the nozzle link already out of the nozzle
        self.first = 0  # global index of link 0
        self.bonded = 0  # links bonded so far, always a prefix of the fiber
        self.base_pos = np.array([0.0, 0.0, self.radius + _PIN_CLEARANCE])
        self.base_quat = np.array(_IDENTITY)
        self.free_start = True  # link 0 hangs on the free start pin (nothing retired yet)
        self.sigma = 0.0  # nozzle arc length
        self.extruder: list[np.ndarray] = []  # nozzle position at each link's bonding
        self.arclength: list[float] = []
        self.fiber: dict[int, np.ndarray] = {}  # global link index -> far end where it lies
        self.taut_arclength: float | None = None
        self.pull_direction = np.array([0.0, 0.0, 1.0])  # into the nozzle
        self.steps = 0
        self.rebuilds = 0
        self.live_links_sum = 0  # sum over steps of the links up to the nozzle link
        self.live_links_max = 0
        self._build_initial_rope()

    # -- building --

    def _build_head(self) -> int:
        """The nozzle: a fixed base at the tip carrying a light slider on a prismatic joint.

        The joint's axis is kept along the fiber in the head (the feed tube). Its velocity
        motor, with target 0 and a force limit, is Coulomb friction: the fiber end rides the
        slider, and slides out only while it pulls harder than the limit. The solver handles
        this implicitly, so no slip rate has to be chosen. See ``_move_nozzle`` for the limit.
        """
        sim, pb = self.sim, self.pb
        mass = _SLIDER_MASS_LINKS * self.p.link_mass
        head = sim.createMultiBody(
            baseMass=0.0,
            baseCollisionShapeIndex=-1,
            basePosition=[0.0, 0.0, self.p.head_height],
            baseOrientation=_IDENTITY,
            linkMasses=[mass],
            linkCollisionShapeIndices=[-1],
            linkVisualShapeIndices=[-1],
            linkPositions=[[0.0, 0.0, 0.0]],
            linkOrientations=[_IDENTITY],
            linkInertialFramePositions=[[0.0, 0.0, 0.0]],
            linkInertialFrameOrientations=[_IDENTITY],
            linkParentIndices=[0],
            linkJointTypes=[pb.JOINT_PRISMATIC],
            linkJointAxis=[[0.0, 0.0, 1.0]],
        )
        sim.changeDynamics(head, 0, localInertiaDiagonal=[self.p.rotational_inertia] * 3)
        sim.setJointMotorControl2(head, 0, pb.VELOCITY_CONTROL, targetVelocity=0.0, force=self.p.feed_tension)
        return head

    def _build_initial_rope(self) -> None:
        """The authors' initial rope: pinned at the start, rising vertically into the nozzle."""
        rise = self.p.head_height - self.base_pos[2]
        count = max(1, math.ceil(rise / self.p.link_length - 1e-9))
        self.slid = rise - (count - 1) * self.p.link_length
        size = count + _RESERVE_START  # the free span grows before the first link bonds
        self._rebuild(np.tile(_IDENTITY, (size, 1)), np.zeros((size, 3)), active=count, pinned=True)

    def _rebuild(self, quats: np.ndarray, vels: np.ndarray, active: int, pinned: bool) -> None:
        """(Re)create the chain from joint states `(n, 4)`, `(n, 3)`; links >= active are
        the reserve."""
        sim, n = self.sim, quats.shape[0]
        if self.body >= 0:
            if self.pin is not None:
                sim.removeConstraint(self.pin)
            sim.removeBody(self.body)
        self.body = sim.createMultiBody(
            baseMass=0.0,
            baseCollisionShapeIndex=-1,
            basePosition=self.base_pos.tolist(),
            baseOrientation=self.base_quat.tolist(),
            linkMasses=[self.p.link_mass] * n,
            # Link 0 has no collision shape: its rear end is the fixed base, which sits on the
            # bed, so a contact there pushes on an immovable point. Bullet's solver then lets
            # the normal impulse grow without bound, which can blow the chain apart (the fiber
            # piles up at the nozzle). Link 1's contact holds link 0 up.
            linkCollisionShapeIndices=[-1] + [self.shape] * (n - 1),
            linkVisualShapeIndices=[-1] * n,
            linkPositions=[[0.0, 0.0, 0.0]] + [[0.0, 0.0, self.p.link_length]] * (n - 1),
            linkOrientations=[_IDENTITY] * n,
            linkInertialFramePositions=[[0.0, 0.0, self.half]] * n,
            linkInertialFrameOrientations=[_IDENTITY] * n,
            linkParentIndices=list(range(n)),
            linkJointTypes=[self.pb.JOINT_SPHERICAL] * n,
            linkJointAxis=[[0.0, 0.0, 1.0]] * n,
        )
        self.size = n
        self.rebuilds += 1
        self._reset_joints(quats, vels)
        for i in range(n):
            sim.changeDynamics(self.body, i, linearDamping=0.04, angularDamping=0.04)
            # Filters must be final now: Bullet never re-pairs proxies that already overlap
            # (the bed plane overlaps everything) when a filter changes later.
            sim.setCollisionFilterGroupMask(self.body, i, _FIBER_GROUP, _BED_GROUP)
        self._set_roles(range(active), active=True)
        self._set_roles(range(active, n), active=False)
        self.top = active - 1
        self.pin = self._pin() if pinned else None

    def _set_roles(self, links: range, active: bool) -> None:
        """Fiber links are full links with free joints (their springs are torques). Reserve
        links are light and held straight on the nozzle link by joint motors. (Light links
        with free joints break Bullet's multibody contact solve.)"""
        scale = 1.0 if active else _RESERVE_MASS
        inertia = [self.p.rotational_inertia * scale] * 3
        for i in links:
            self.sim.changeDynamics(self.body, i, mass=self.p.link_mass * scale, localInertiaDiagonal=inertia)
        gain, force = (0.0, 0.0) if active else (1.0, _RESERVE_MOTOR_FORCE)
        for chunk in _chunks(links):
            n = len(chunk)
            self.sim.setJointMotorControlMultiDofArray(
                self.body,
                chunk,
                self.pb.POSITION_CONTROL,
                targetPositions=[_IDENTITY] * n,
                targetVelocities=[[0.0, 0.0, 0.0]] * n,
                positionGains=[gain] * n,
                velocityGains=[gain] * n,
                forces=[[force] * 3] * n,
            )

    def _pin(self) -> int:
        """Pin the nozzle link to the nozzle tip at the point that has slid out so far."""
        cid = self.sim.createConstraint(
            self.head,
            0,
            self.body,
            self.top,
            self.pb.JOINT_POINT2POINT,
            [0.0, 0.0, 0.0],
            [0.0, 0.0, 0.0],
            self._pin_pivot(),
        )
        # pybullet caps user constraints at 500 by default; the pin must never give way.
        self.sim.changeConstraint(cid, maxForce=_PIN_MAX_FORCE)
        return cid

    def _pin_pivot(self) -> list[float]:
        """The nozzle tip in the nozzle link's centre-of-mass frame."""
        return [0.0, 0.0, self.slid - self.half]

    def _link_states(self, count: int) -> tuple[np.ndarray, ...]:
        """Centres, quaternions, linear and angular velocities of links 0..count-1."""
        states = self.sim.getLinkStates(
            self.body, list(range(count)), computeLinkVelocity=1, computeForwardKinematics=1
        )
        flat = np.array([s[0] + s[1] + s[6] + s[7] for s in states])  # one array: cheaper
        return flat[:, 0:3], flat[:, 3:7], flat[:, 7:10], flat[:, 10:13]

    def _joint_states(self, quat: np.ndarray, ang: np.ndarray) -> tuple[np.ndarray, ...]:
        """Joint quaternions (child relative to parent) `(k, 4)` and relative angular
        velocities in the child frame `(k, 3)`, from the links' world states.

        pybullet reports joint states only for a body's first 128 coordinates, so they are
        derived here.
        """
        parent = np.concatenate([self.base_quat[None], quat[:-1]])
        parent_ang = np.concatenate([np.zeros((1, 3)), ang[:-1]])
        relative = _qconj_mul(parent, quat)
        return relative, _qrotate(_qconj(quat), ang - parent_ang)

    def _reset_joints(self, quats: np.ndarray, vels: np.ndarray) -> None:
        for chunk in _chunks(range(quats.shape[0])):
            self.sim.resetJointStatesMultiDof(
                self.body,
                chunk,
                targetValues=quats[chunk].tolist(),
                targetVelocities=vels[chunk].tolist(),
            )

    def _resize(self, size: int) -> None:
        """Rebuild the chain with ``size`` links, adding or dropping reserve at the top."""
        keep = min(size, self.size)
        _, quat, _, ang = self._link_states(keep)
        quats, vels = self._joint_states(quat, ang)
        extra = size - keep
        quats = np.concatenate([quats, np.tile(_IDENTITY, (extra, 1))])
        vels = np.concatenate([vels, np.zeros((extra, 3))])
        self._rebuild(quats, vels, active=self.top + 1, pinned=self.pin is not None)

    # -- events --

    def _spawn(self) -> None:
        """The nozzle link has slid out: the next link, inside the head, takes its place."""
        if self.top + 1 >= self.size:
            if self.size + _RESERVE_REFILL > _MAX_CHAIN:
                raise BulletPileUpError(
                    f"the fiber piled up at the nozzle instead of bonding: more than {_MAX_CHAIN} live links, "
                    f"the most the Bullet chain holds, {self.progress()}. Smooth the path's tightest "
                    "turns, or lay it with the leash simulator (--simulator leash)"
                )
            self._resize(self.size + _RESERVE_REFILL)
        self.sim.removeConstraint(self.pin)
        self._set_roles(range(self.top + 1, self.top + 2), active=True)
        self.top += 1
        self.slid -= self.p.link_length
        self.pin = self._pin()

    def _retire_oldest(self) -> None:
        """Take link 0 out of the world: the base moves to its far end, the joints shift."""
        pos, quat, _, ang = self._link_states(self.size)
        quats, vels = self._joint_states(quat, ang)
        far_end = pos[0] + self.half * _qaxis(quat[:1])[0]
        self.fiber[self.first] = far_end[:2].copy()
        self.base_pos, self.base_quat = far_end, quat[0]
        if self.pin is not None:
            self.sim.removeConstraint(self.pin)
        self.sim.resetBasePositionAndOrientation(self.body, self.base_pos.tolist(), self.base_quat.tolist())
        self._reset_joints(np.concatenate([quats[1:], [_IDENTITY]]), np.concatenate([vels[1:], np.zeros((1, 3))]))
        # Roles stay with the indices, except that the old nozzle link's index now holds the
        # first reserve link (after the cut, the index freed at the end).
        self.top -= 1
        self._set_roles(range(self.top + 1, self.top + 2), active=False)
        if self.pin is not None:
            self.pin = self._pin()
        self.first += 1
        self.free_start = False
        if self.size - 1 - self.top > _RESERVE_MAX:
            self._resize(self.top + 1 + _RESERVE_REFILL)

    def _cut(self) -> None:
        """The nozzle reached the path end: cut the fiber there, without the reserve."""
        active = self.top + 1
        _, quat, _, ang = self._link_states(active)
        self._rebuild(*self._joint_states(quat, ang), active=active, pinned=False)

    # -- stepping --

    def read_state(self) -> _State:
        pos, quat, lin, ang = self._link_states(self.top + 1)
        if not (np.isfinite(pos).all() and np.isfinite(lin).all()):
            raise BulletNonFiniteError(
                f"the Bullet simulation diverged to non-finite link states, {self.progress()}. "
                "Try a smaller BulletParams.time_step or more solver_iterations, or lay the path "
                "with the leash simulator (--simulator leash)"
            )
        parent = np.concatenate([self.base_quat[None], quat[:-1]])
        bend_rate = ang.copy()
        bend_rate[1:] -= ang[:-1]  # relative to the parent (the base does not move)
        # A joint's rotation vector is the same in the parent and the child frame.
        bend = _qrotate(quat, _rotvec(_qconj_mul(parent, quat)))
        return _State(pos=pos, quat=quat, lin=lin, ang=ang, bend=bend, bend_rate=bend_rate)

    def bending_torques(self, state: _State) -> np.ndarray:
        """Joint spring and damper torques on links 0..top, world frame, `(k, 3)`."""
        k, c = self.p.spring_stiffness, self.p.effective_damping
        on_child = -k * state.bend - c * state.bend_rate
        if self.free_start:
            on_child[0] = 0.0
        total = on_child.copy()
        total[:-1] -= on_child[1:]  # each joint's reaction on its parent (the base: none)
        if self.pin is not None:  # the feed tube holds the fiber in the head vertical
            total[-1] -= k * _rotvec(state.quat[-1:])[0] + c * state.ang[-1]
        return total

    def step(self) -> None:
        """One time step: bond, retire, push torques, move the nozzle, step, feed."""
        p, sim = self.p, self.sim
        state = self.read_state()
        self._bond(state)
        if self.done:
            return
        changed = False
        if self.bonded - self.first > p.keep_bonded and self.top >= 2:
            self._retire_oldest()
            changed = True
        if self.pin is not None and self.sigma >= self.nozzle.length:
            self._cut()
            changed = True
        if changed:
            state = self.read_state()
        apply, body, frame = sim.applyExternalTorque, self.body, self.pb.WORLD_FRAME
        for i, torque in enumerate(self.bending_torques(state).tolist()):  # one call per link: no batch call
            apply(body, i, torque, frame)
        if self.pin is not None:
            self._move_nozzle(_qaxis_one(state.quat[-1].tolist()))
        sim.stepSimulation()
        self.steps += 1
        self.live_links_sum += self.top + 1
        self.live_links_max = max(self.live_links_max, self.top + 1)
        if self.pin is not None:
            self._feed()

    def _move_nozzle(self, tube: np.ndarray) -> None:
        """Advance the nozzle along the path, its slider along the fiber in the head.

        The fiber leaves the nozzle over its lip like over a pulley: it slides once the
        tension there, of any direction, exceeds T. The slider only feels the tension's
        component along the tube, so its friction limit is T cos(angle between the last pull
        and the tube). A push into the nozzle is held at T.
        """
        self.sigma = min(self.sigma + self.p.speed * self.p.time_step, self.nozzle.length)
        x, y = self.nozzle.at(self.sigma)
        self.sim.resetBasePositionAndOrientation(self.head, [x, y, self.p.head_height], _quat_from_z(tube).tolist())
        velocity = self.sim.getJointState(self.head, 0)[1]
        self.sim.resetJointState(self.head, 0, 0.0, targetVelocity=velocity)
        cosine = float(self.pull_direction @ tube)
        limit = self.p.feed_tension * (cosine if cosine > 0.0 else 1.0)
        self.sim.setJointMotorControl2(self.head, 0, self.pb.VELOCITY_CONTROL, targetVelocity=0.0, force=limit)

    def _feed(self) -> None:
        """Pay out the fiber the slider let slide out of the nozzle in this step."""
        force = self.sim.getConstraintState(self.pin)  # the nozzle's pull on the fiber
        magnitude = math.hypot(*force)
        if magnitude > 1e-6 * self.p.feed_tension:
            self.pull_direction = np.array(force) / magnitude
        out = -self.sim.getJointState(self.head, 0)[0]  # the fiber slides along -axis
        if out <= 0.0:
            return  # held by friction (pushing the fiber back in never retracts it)
        if self.taut_arclength is None:
            self.taut_arclength = self.sigma
        # The fiber point at the nozzle tip moves up the link; the slider is re-zeroed in
        # the next step, so the pin stays where it is in the world.
        self.slid += out
        while self.slid >= self.p.link_length:
            self._spawn()
        self.sim.changeConstraint(self.pin, jointChildPivot=self._pin_pivot())

    def _bond(self, state: _State) -> None:
        """Bond the links that touched down and stopped, each with all links before it."""
        lo = self.bonded - self.first
        hi = self.top if self.pin is not None else self.top + 1  # the nozzle link never bonds
        hi = min(hi, lo + self.max_links - self.bonded)
        if hi <= lo:
            return
        down = state.pos[lo:hi, 2] <= self.radius + self.p.bond_height
        lin = state.lin[lo:hi]
        stopped = (lin * lin).sum(axis=1) <= self.p.bond_speed**2
        landed = np.flatnonzero(down & stopped)
        if landed.size:
            count = int(landed[-1]) + 1
            self.extruder.extend([self.nozzle.at(self.sigma)] * count)
            self.arclength.extend([self.sigma] * count)
            self.bonded += count

    def progress(self) -> str:
        """Where the run stands, in words, for error messages."""
        return (
            f"after {self.steps * self.p.time_step:.1f} s of simulated time with "
            f"{self.bonded * self.p.link_length:.2f} of {self.p.max_links * self.p.link_length:.2f} units "
            f"of fiber bonded, the nozzle at {self.sigma:.2f} of the path's {self.nozzle.length:.2f} units "
            f"and {self.top + 1} live links"
        )

    @property
    def done(self) -> bool:
        return self.bonded >= self.max_links or self.finished

    @property
    def finished(self) -> bool:
        """The fiber was cut at the path end and all of it has bonded."""
        return self.pin is None and self.bonded == self.first + self.top + 1

    def laid_fiber(self) -> LaidFiber:
        """The laid fiber: the retired links' recorded far ends, then the live bonded ones."""
        state = self.read_state()
        live = self.bonded - self.first
        far_ends = state.pos[:live, :2] + self.half * _qaxis(state.quat)[:live, :2]
        for i in range(live):
            self.fiber[self.first + i] = far_ends[i]
        start = np.zeros((1, 2))
        points = np.array([self.fiber[i] for i in range(self.bonded)]).reshape(-1, 2)
        return LaidFiber(
            extruder=np.concatenate([start, np.array(self.extruder).reshape(-1, 2)]),
            fiber=np.concatenate([start, points]),
            extruder_arclength=np.concatenate([[0.0], np.array(self.arclength)]),
            ran_out_of_fiber=not self.finished,
        )


def _run(path: np.ndarray, params: BulletParams, stats: dict | None = None) -> tuple[LaidFiber, float]:
    """Simulate one origin-based path; fill ``stats`` if given.

    Returns:
        The laid fiber and the anchor's knot: the nozzle arc length of the first slip.
    """
    pb = import_pybullet()
    started = time.monotonic()
    deadline = started + params.wall_time_limit
    max_steps = math.ceil(params.time_limit / params.time_step - 1e-9)
    with _quiet_output():
        world = _FiberWorld(pb, params, _Nozzle(path))
        try:
            for count in range(max_steps + 1):
                if world.done:
                    break
                if count == max_steps:
                    raise BulletTimeLimitError(
                        f"the Bullet run hit its time limit of {params.time_limit:g} s of simulated time "
                        f"before all the fiber bonded, {world.progress()}. The fiber came to rest too "
                        "slowly to bond: raise BulletParams.time_limit, or lay the path with the leash "
                        "simulator (--simulator leash)"
                    )
                if count % 256 == 0 and time.monotonic() > deadline:
                    raise BulletWallClockError(
                        f"the Bullet run hit its wall-clock limit of {params.wall_time_limit:g} s "
                        f"({time.monotonic() - started:.0f} s elapsed), {world.progress()}. The machine "
                        "may be busy: run fewer jobs at once, raise BulletParams.wall_time_limit, or lay "
                        "the path with the leash simulator (--simulator leash)"
                    )
                world.step()
            laid = world.laid_fiber()
        finally:
            world.sim.close()
            if stats is not None:
                stats.update(
                    steps=world.steps,
                    simulated_seconds=world.steps * params.time_step,
                    live_links_mean=world.live_links_sum / max(world.steps, 1),
                    live_links_max=world.live_links_max,
                    chain_builds=world.rebuilds,
                    solver_iterations=params.solver_iterations,
                )
    if laid.fiber.shape[0] < 2:
        raise BulletNoBondError(
            f"no fiber bonded along the path of {world.nozzle.length:.3f} units, "
            f"{world.progress()}: the path is too short for the fiber to reach the bed; lengthen it"
        )
    first_bond = float(laid.extruder_arclength[1])
    taut = first_bond if world.taut_arclength is None else world.taut_arclength
    return laid, min(taut, first_bond)


def _check_path(extruder_path: np.ndarray, params: BulletParams) -> np.ndarray:
    path = np.asarray(extruder_path, dtype=float)
    if path.ndim != 2 or path.shape[1] != 2 or path.shape[0] < 2:
        raise ValueError(f"extruder_path must have shape (n >= 2, 2), got {path.shape}")
    if not np.isfinite(path).all():
        raise ValueError("extruder_path has non-finite values")
    if np.hypot(*np.diff(path, axis=0).T).sum() < params.link_length:
        raise ValueError(f"extruder_path is shorter than one link ({params.link_length})")
    return path


def _lay(path: np.ndarray, params: BulletParams, stats: dict | None = None) -> tuple[LaidFiber, float]:
    """Translate to the origin, simulate, translate back. Returns the fiber and its knot."""
    start = path[0].copy()
    laid, taut = _run(path - start, params, stats)
    shifted = LaidFiber(
        extruder=laid.extruder + start,
        fiber=laid.fiber + start,
        extruder_arclength=laid.extruder_arclength,
        ran_out_of_fiber=laid.ran_out_of_fiber,
    )
    return shifted, taut


def lay_fiber_bullet(extruder_path: np.ndarray, params: BulletParams, *, stats: dict | None = None) -> LaidFiber:
    """Lay fiber along one commanded extruder path with the Bullet simulator.

    Args:
        extruder_path: commanded nozzle path, `(n, 2)`, n >= 2. It is translated to start at
            the origin for the simulation, and the result is translated back.
        params: simulator parameters.
        stats: if given, filled with the run's cost figures (also when it fails): ``steps``,
            ``simulated_seconds``, ``live_links_mean`` and ``live_links_max`` (links up to
            the nozzle link), ``chain_builds`` and ``solver_iterations``.

    Returns:
        The laid fiber: k rows pairing the nozzle position when each link bonded with where
        that link lies (row 0 the anchor; see the module docstring).

    Raises:
        ValueError: if the path is not `(n, 2)`, not finite, or shorter than one link.
        BulletSimulationError: if the run fails: a subclass per cause (time limit, wall-clock
            limit, pile-up, non-finite states, nothing bonded), its ``cause`` one of
            ``FAILURE_CAUSES``, its message self-contained (what happened, the run's figures,
            what to change).
        ImportError: if pybullet is not installed.
    """
    return _lay(_check_path(extruder_path, params), params, stats)[0]


def touchdown_at_design_points(laid: LaidFiber, taut_arclength: float, design_arclength: np.ndarray) -> np.ndarray:
    """Touchdown point at each design point's nozzle arc length (the fixed-size contract).

    Args:
        laid: a laid fiber with k >= 2 rows (row 0 the anchor).
        taut_arclength: nozzle arc length up to which the anchor is the touchdown point.
        design_arclength: nozzle arc length of each design point, `(n,)`.

    Returns:
        Touchdown points `(n, 2)`: linear in nozzle arc length between bonding events, the
        anchor before ``taut_arclength``, and the fiber end after the last event.
    """
    knots = laid.extruder_arclength.copy()
    knots[0] = min(taut_arclength, knots[1])
    last = knots.size - 1
    # side="right": at a knot shared by several events, the latest event applies.
    after = np.searchsorted(knots, design_arclength, side="right")
    lo, hi = np.clip(after - 1, 0, last), np.clip(after, 0, last)
    gap = knots[hi] - knots[lo]
    frac = np.clip((design_arclength - knots[lo]) / np.where(gap > 0, gap, 1.0), 0.0, 1.0)
    frac = np.where(gap > 0, frac, 0.0)[:, None]
    return laid.fiber[lo] + frac * (laid.fiber[hi] - laid.fiber[lo])


def simulate_paths_bullet(
    paths: np.ndarray, params: BulletParams | Sequence[BulletParams], strict: bool = False
) -> np.ndarray:
    """The Bullet realization U: extruder paths -> paired fiber points (fixed-size contract).

    The contract is that of ``leash.simulate_paths``. Paths run one after another in this
    process; parallelize over processes (one pybullet client each).

    Args:
        paths: commanded extruder paths, `(b, n, 2)`, n >= 2. Each row is one complete print.
        params: one parameter set for all paths, or one per path (length b).
        strict: raise a failed simulation's :class:`BulletSimulationError` (its cause and what to
            change) instead of leaving its row NaN.

    Returns:
        u, `(b, n, 2)`: ``u[p, i]`` is the touchdown point when the nozzle is at
        ``paths[p, i]``, and ``u[p, -1]`` is the end of the laid fiber. Rows with non-finite
        input, a path shorter than one link, or a failed simulation are NaN.

    Raises:
        ValueError: on a bad shape or a params sequence of the wrong length.
        ImportError: if pybullet is not installed.
    """
    paths = np.asarray(paths, dtype=float)
    if paths.ndim != 3 or paths.shape[2] != 2 or paths.shape[1] < 2:
        raise ValueError(f"paths must have shape (b, n >= 2, 2), got {paths.shape}")
    if isinstance(params, BulletParams):
        params_list = [params] * paths.shape[0]
    else:
        params_list = list(params)
        if len(params_list) != paths.shape[0]:
            raise ValueError(f"got {len(params_list)} BulletParams for {paths.shape[0]} paths")
        if not all(isinstance(p, BulletParams) for p in params_list):
            raise ValueError("params must be BulletParams or a sequence of BulletParams")
    import_pybullet()  # fail early, with the install hint
    u = np.full(paths.shape, np.nan)
    for row, (path, p) in enumerate(zip(paths, params_list, strict=True)):
        try:
            laid, taut = _lay(_check_path(path, p), p)
        except (ValueError, BulletSimulationError):
            if strict:
                raise
            continue  # no realization: the row stays NaN
        arclength = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(path, axis=0).T))])
        u[row] = touchdown_at_design_points(laid, taut, arclength)
    return u
