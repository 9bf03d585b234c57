"""Bullet (pybullet) fiber-laying simulator: a second true simulator U of the extruder-path problem.

This is a rigid-body re-creation of the authors' closed Bullet "3D printing" simulator, built
from what their configuration files reveal (``original-code-facts.md`` sections 2.3-2.5). The
source of their simulator is not public, so the mechanisms below are inferred; each parameter's
provenance is listed in ``PARAM_SOURCES``. It is far slower than the leash model (seconds per
print instead of milliseconds) and is meant for cross-checks and small datasets.

**World.** Headless (``pybullet.DIRECT``), z up, the design plane is the bed's x-y plane (the
authors' Bullet world is y up with the design in x-z; only the naming differs). Gravity is 10
(Bullet's example-framework default; the authors' value is not in their config).

**Fiber.** A chain of capsule links of length ``link_length`` and diameter ``link_thickness``,
mass ``link_mass`` each. Neighbours are joined end to end by point-to-point constraints (ERP
``joint_erp``). The links collide with the bed only: link-link pairs are filtered out, since a
self-colliding chain stalls (``fiber-simulator-notes.md``, section 2).

**Bending.** Each joint carries an elastic restoring torque -k phi, where phi is the rotation
vector of one link relative to its neighbour (k = ``spring_stiffness``, torque per radian per
joint; this is also the torsional stiffness), plus relative damping -c omega_rel
(c = ``spring_damping``). The torques are explicit: pybullet's user constraints have no angular
springs, and force-clamped constraints used as springs (the authors' Bullet 6-DoF "spring",
a motor whose force limit is k |phi|) did not converge to the elastic statics in Bullet's
iterative solver in our tests. Explicit springs are stable only if the fastest bending mode
(neighbouring links rotating in opposite directions, omega^2 = 4 k / J) is resolved by the
time step, so each link's rotational inertia is raised to J = max(J_capsule, 8 k dt^2), which
gives omega dt <= 0.71. This slows only the link-scale zigzag mode: the free span's own
modes keep most of their speed, and the nozzle stays far slower than transverse waves on the
span. The damping is evaluated semi-implicitly for the same mode,
c_eff = c / (1 + 4 c dt / J), so it cannot destabilize either. On a cantilever of 10-20
links these torques reproduce the discrete elastica (tip within 2 %).

**Bed.** A static plane. Bullet multiplies the two bodies' friction coefficients and caps the
product at 10 (``btManifoldResult``, MAX_FRICTION), so the authors' bed friction of 100
(link friction 1) acts as 10.

**Print head and feed.** The head is kinematic: its nozzle tip moves along the extruder path
at constant height ``head_height`` and constant speed ``speed``. The fiber passes through the
nozzle: the top link is pinned to the nozzle tip by a point-to-point constraint whose pivot
slides along the link as fiber is pulled out, and the nozzle holds the fiber vertical with the
same joint spring as between links. The fiber slides out when the tension at the nozzle (the
pin's force) exceeds the feed friction T, at ``slip_ratio`` times the print speed; otherwise
it is held. Once a link has slid out completely, a new link is spawned above it, inside the
nozzle.

The authors' parameters imply T. Their fiber is dragged by friction against the head (head
friction mu_h = 1.81 carbon fiber / 1.51 Kevlar), and their initial rope lies over the head
along a horizontal feed of 0.15. So T = mu_h x the weight of that feed,
T = mu_h (feed_length / link_length) link_mass g. With T per fiber weight per length w,
T / w = mu_h feed_length = 0.27 (carbon fiber) and 0.23 (Kevlar). These are the catenary
lengths of the free span. A heavy fiber hanging from the nozzle under that tension touches down
about 0.14 / 0.12 behind it (catenary from height 0.041, ignoring bending). This is the same
lag as the leash presets' free lengths (0.15 / 0.12), which were chosen independently.

**Start.** As in the authors' initial rope, the fiber is anchored at the path start on the bed
(a free pin) and rises vertically to the nozzle directly above it.

**Bonding and retirement.** A link bonds when it touches down and stops: its centre is within
1e-4 of its resting height (the authors' ``simulationStopHeightThreshold`` = thickness / 2 +
1e-4), its speed is below ``bond_speed``, and every earlier link has bonded. Bonded links stay
dynamic while they are among the last ``keep_bonded`` bonded links, so the fiber behind the
touchdown can still be dragged. Older links are removed from the world. The next link is then
pinned where it lies, and held straight relative to the removed link's final orientation. This
keeps the cost per step flat: about 15-30 live links, whatever the fiber length.

**End.** Printing stops when ``fiber_limit`` of fiber has bonded (floor(fiber_limit /
link_length) links; authors' ``simulationLengthLimit`` = 4.35). The rest of the fiber is cut
off. If the nozzle reaches the end of the path first, the fiber is cut at the nozzle and the
free span falls onto the bed; its links bond with the nozzle at the path end.

**Pairing (same data contract as ``leash.lay_fiber``).** Row 0 is (path start, path start),
the anchor. Row j >= 1 pairs the nozzle position when link j - 1 bonded (extruder point) with
that link's far end where it finally lies (fiber point). Consecutive fiber points are about
``link_length`` apart (the point-to-point constraints stretch slightly under tension). Paths
are translated to start at the origin and back, so any start works.

**Fixed-size contract (``simulate_paths_bullet``).** Identical to ``leash.simulate_paths``:
``u[p, i]`` is the touchdown point when the nozzle is at ``paths[p, i]``. It is interpolated
linearly in nozzle arc length between bonding events. It is the start point until the span
first goes taut, i.e. until fiber is first pulled out of the nozzle; that moment is the
anchor's knot. After the last event it is the fiber end. Rows with non-finite input, with a path
shorter than one link, or whose simulation failed are NaN.

**Failure.** A run fails (``BulletSimulationError``; a NaN row in ``simulate_paths_bullet``)
when it exceeds ``time_limit`` seconds of simulated time (the authors' ``simulationTimeLimit``
= 200, their "Time limit exceeded."), exceeds ``wall_time_limit`` seconds of wall-clock time,
or produces non-finite states. A failed run never returns a fiber.

**Determinism.** Each print runs in a fresh DIRECT client with a fixed time step, fixed solver
iterations and a deterministic broadphase pair order, so the same path and parameters give a
bit-identical fiber within one pybullet build and machine.

**Cost.** One step costs about 0.2-0.3 ms: one pybullet step of ~20 live links plus ~3 API
calls per link from Python. A 4.35-fiber print needs 5-9 units of nozzle travel at 0.06 per
second, i.e. 17k-30k steps.
"""

from __future__ import annotations

import contextlib
import ctypes
import functools
import math
import os
import sys
import time
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, fields
from types import MappingProxyType

import numpy as np

from amorsyn.problems.extruder_path.leash import FIBER_LIMIT, LaidFiber

__all__ = [
    "BULLET_MATERIALS",
    "PARAM_SOURCES",
    "BulletParams",
    "BulletSimulationError",
    "bullet_material",
    "import_pybullet",
    "lay_fiber_bullet",
    "simulate_paths_bullet",
    "touchdown_at_design_points",
]

_MISSING_PYBULLET = "the bullet simulator needs pybullet: pip install amorsyn[bullet]"
_FIBER_GROUP, _BED_GROUP = 1, 2  # collision filter bits: fiber links touch the bed only
_STOP_HEIGHT_MARGIN = 1e-4  # authors' simulationStopHeightThreshold = thickness / 2 + 1e-4
_INERTIA_FACTOR = 8.0  # J >= 8 k dt^2 keeps the zigzag mode at omega dt <= 1 / sqrt(2)


class BulletSimulationError(RuntimeError):
    """A Bullet run failed: time limit, wall-clock limit or non-finite state."""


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
        joint_erp: error-reduction parameter of the point-to-point joints.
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
        bond_speed: speed below which a touched-down link counts as stopped (bonded).
        slip_ratio: fiber pull-out speed while slipping, in multiples of ``speed``.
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
    solver_iterations: int = 50
    fiber_limit: float = FIBER_LIMIT
    time_limit: float = 200.0
    wall_time_limit: float = 120.0
    keep_bonded: int = 5
    bond_speed: float = 0.01
    slip_ratio: float = 2.0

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
        return int(math.floor(self.fiber_limit / self.link_length + 1e-9))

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
        "joint_erp": "authors' ropeP2PERP",
        "bed_friction": "authors' groundFrictionCoefficient (Bullet caps the product at 10)",
        "feed_length": "authors' initial rope: 0.15 horizontal run over the head",
        "head_height": "authors' simulationInitHeightThreshold = printerOriginY - "
        "printerHeight / 2 = 0.055 - 0.01375",
        "speed": "authors' simulationPrintingSpeed",
        "time_step": "authors' simulationTimeStepSize",
        "gravity": "inferred: Bullet example-framework default (not in the authors' config)",
        "solver_iterations": "numerical: pybullet default",
        "fiber_limit": "authors' simulationLengthLimit",
        "time_limit": "authors' simulationTimeLimit",
        "wall_time_limit": "numerical safeguard",
        "keep_bonded": "numerical: links behind the touchdown kept dynamic",
        "bond_speed": "numerical: 'stopped' threshold for bonding",
        "slip_ratio": "numerical: fiber pull-out speed while the nozzle friction slips",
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


@contextlib.contextmanager
def _quiet_stdout() -> Iterator[None]:
    """Send the process's C-level stdout (fd 1) to /dev/null; pybullet prints there."""
    with contextlib.suppress(Exception):
        sys.stdout.flush()
    saved = os.dup(1)
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, 1)
        yield
    finally:
        # C stdio buffers when stdout is not a terminal: flush it while fd 1 is /dev/null.
        with contextlib.suppress(Exception):
            ctypes.CDLL(None).fflush(None)
        os.dup2(saved, 1)
        os.close(saved)
        os.close(devnull)


def import_pybullet():
    """Import pybullet without its build banner on stdout.

    Returns:
        The ``pybullet`` module.

    Raises:
        ImportError: with an install hint if pybullet is missing.
    """
    if "pybullet" in sys.modules:
        return sys.modules["pybullet"]
    try:
        with _quiet_stdout():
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


# ---- rotations ----------------------------------------------------------------------------------


def _quat_to_matrix(q: np.ndarray) -> np.ndarray:
    """Rotation matrices `(k, 3, 3)` from pybullet quaternions (x, y, z, w) `(k, 4)`."""
    x, y, z, w = q.T
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], -1),
            np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], -1),
            np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], -1),
        ],
        -2,
    )


def _rotation_vector(r: np.ndarray) -> np.ndarray:
    """Rotation vectors (axis x angle) `(k, 3)` of rotation matrices `(k, 3, 3)`."""
    cos = np.clip((np.trace(r, axis1=-2, axis2=-1) - 1.0) / 2.0, -1.0, 1.0)
    angle = np.arccos(cos)
    skew = np.stack([r[:, 2, 1] - r[:, 1, 2], r[:, 0, 2] - r[:, 2, 0], r[:, 1, 0] - r[:, 0, 1]], -1)
    sin = np.sin(angle)
    # angle / (2 sin angle), with its series near 0 where the ratio is 0/0.
    scale = np.where(angle < 1e-4, 0.5 + angle**2 / 12.0, angle / (2.0 * np.maximum(sin, 1e-300)))
    return skew * scale[:, None]


# ---- the simulation -----------------------------------------------------------------------------


class _Nozzle:
    """The nozzle's plan-view position at arc length sigma along the (origin-based) path."""

    def __init__(self, path: np.ndarray):
        self.path = path
        seg = np.hypot(*np.diff(path, axis=0).T)
        self.cum = np.concatenate([[0.0], np.cumsum(seg)])
        self.length = float(self.cum[-1])

    def at(self, sigma: float) -> np.ndarray:
        sigma = min(max(sigma, 0.0), self.length)
        return np.array([np.interp(sigma, self.cum, self.path[:, 0]),
                         np.interp(sigma, self.cum, self.path[:, 1])])


@dataclass
class _Record:
    """Bonding events and final fiber points, one entry per bonded link."""

    extruder: list
    arclength: list
    fiber: dict  # global link index -> far end (x, y)
    taut_arclength: float | None = None


class _FiberWorld:
    """The pybullet scene of one print and its stepping loop."""

    def __init__(self, pb, params: BulletParams, nozzle: _Nozzle):
        self.pb = pb
        self.p = params
        self.nozzle = nozzle
        self.sim = _Client(pb)
        sim = self.sim
        sim.setGravity(0.0, 0.0, -params.gravity)
        sim.setTimeStep(params.time_step)
        sim.setPhysicsEngineParameter(
            numSolverIterations=params.solver_iterations, deterministicOverlappingPairs=1
        )
        self.radius = params.link_thickness / 2.0
        self.half = params.link_length / 2.0
        self.shape = sim.createCollisionShape(
            pb.GEOM_CAPSULE, radius=self.radius, height=params.link_length
        )
        bed = sim.createMultiBody(0.0, sim.createCollisionShape(pb.GEOM_PLANE))
        sim.changeDynamics(bed, -1, lateralFriction=params.bed_friction)
        sim.setCollisionFilterGroupMask(bed, -1, _BED_GROUP, _FIBER_GROUP)
        self.head = sim.createMultiBody(0.0, -1, -1, [0.0, 0.0, params.head_height])

        self.anchor = -1  # static body the oldest live link is pinned to
        self.links: list[int] = []  # live links in fiber order
        self.joints: list[int] = []  # joints[i]: constraint at the rear end of links[i]
        self.first = 0  # global index of links[0]
        self.spawned = 0  # links created so far
        self.bonded = 0  # links bonded so far (a prefix of the fiber)
        self.frozen: np.ndarray | None = None  # orientation of the last retired link
        self.slid = 0.0  # fiber pulled out of the nozzle along the top link
        self.pin: int | None = None
        self.sigma = 0.0  # nozzle arc length
        self.time = 0.0
        self.record = _Record(extruder=[], arclength=[], fiber={})
        self._build_initial_rope()

    # -- scene edits --

    def _new_link(self, centre, quat, lin=(0.0, 0.0, 0.0), ang=(0.0, 0.0, 0.0)) -> int:
        sim, p = self.sim, self.p
        body = sim.createMultiBody(p.link_mass, self.shape, -1, list(centre), list(quat))
        j = p.rotational_inertia
        sim.changeDynamics(body, -1, lateralFriction=1.0, localInertiaDiagonal=[j, j, j])
        sim.setCollisionFilterGroupMask(body, -1, _FIBER_GROUP, _BED_GROUP)
        sim.resetBaseVelocity(body, list(lin), list(ang))
        self.spawned += 1
        return body

    def _p2p(self, parent: int, child: int, parent_pivot, child_pivot) -> int:
        cid = self.sim.createConstraint(
            parent, -1, child, -1, self.pb.JOINT_POINT2POINT, [0.0, 0.0, 0.0],
            list(parent_pivot), list(child_pivot),
        )
        self.sim.changeConstraint(cid, erp=self.p.joint_erp)
        return cid

    def _build_initial_rope(self) -> None:
        """Anchor on the bed at the origin, rising vertically into the nozzle."""
        p = self.p
        rise = p.head_height - self.radius  # anchor (centre line on the bed) to nozzle tip
        count = max(1, math.ceil(rise / p.link_length - 1e-9))
        self.slid = rise - (count - 1) * p.link_length  # top link's length below the tip
        identity = (0.0, 0.0, 0.0, 1.0)
        for i in range(count):
            centre = (0.0, 0.0, self.radius + (i + 0.5) * p.link_length)
            body = self._new_link(centre, identity)
            if i == 0:
                # A free pin to a static anchor body: the fiber is glued at its start.
                self.anchor = self.sim.createMultiBody(0.0, -1, -1, [0.0, 0.0, self.radius])
                joint = self._p2p(self.anchor, body, (0.0, 0.0, 0.0), (0.0, 0.0, -self.half))
            else:
                joint = self._p2p(self.links[-1], body, (0, 0, self.half), (0, 0, -self.half))
            self.links.append(body)
            self.joints.append(joint)
        self.pin = self._p2p(self.head, self.links[-1], (0.0, 0.0, 0.0), self._pin_pivot())

    def _pin_pivot(self) -> tuple[float, float, float]:
        return (0.0, 0.0, self.slid - self.half)

    def _spawn(self, state: _State) -> None:
        """A link has slid out of the nozzle: spawn the next one above it, inside the nozzle."""
        top = len(self.links) - 1
        axis = state.rot[top][:, 2]
        centre = state.pos[top] + self.p.link_length * axis
        lin = state.lin[top] + np.cross(state.ang[top], self.p.link_length * axis)
        body = self._new_link(centre, state.quat[top], lin, state.ang[top])
        joint = self._p2p(self.links[-1], body, (0, 0, self.half), (0, 0, -self.half))
        self.links.append(body)
        self.joints.append(joint)
        self.sim.removeConstraint(self.pin)
        self.slid -= self.p.link_length
        self.pin = self._p2p(self.head, body, (0.0, 0.0, 0.0), self._pin_pivot())

    def _retire_oldest(self, state: _State) -> None:
        """Remove links[0] from the world and pin links[1] where it lies."""
        far_end = state.pos[0] + self.half * state.rot[0][:, 2]
        self.record.fiber[self.first] = far_end[:2].copy()
        self.frozen = state.rot[0].copy()
        self.sim.removeConstraint(self.joints[0])
        self.sim.removeConstraint(self.joints[1])
        self.sim.removeBody(self.links[0])
        rear = state.pos[1] - self.half * state.rot[1][:, 2]
        self.sim.removeBody(self.anchor)
        self.anchor = self.sim.createMultiBody(0.0, -1, -1, list(rear))
        self.joints[1] = self._p2p(self.anchor, self.links[1], (0, 0, 0), (0, 0, -self.half))
        del self.links[0], self.joints[0]
        self.first += 1

    def _cut(self) -> None:
        """The nozzle reached the path end: cut the fiber there and let the span fall."""
        self.sim.removeConstraint(self.pin)
        self.pin = None

    # -- stepping --

    def read_state(self) -> _State:
        poses = [self.sim.getBasePositionAndOrientation(b) for b in self.links]
        vels = [self.sim.getBaseVelocity(b) for b in self.links]
        quat = np.array([q for _, q in poses])
        state = _State(
            pos=np.array([x for x, _ in poses]),
            quat=quat,
            rot=_quat_to_matrix(quat),
            lin=np.array([v for v, _ in vels]),
            ang=np.array([w for _, w in vels]),
        )
        if not (np.isfinite(state.pos).all() and np.isfinite(state.lin).all()):
            raise BulletSimulationError("the simulation produced non-finite states")
        return state

    def bending_torques(self, state: _State) -> np.ndarray:
        """Joint spring and damper torques on every live link, world frame, `(k, 3)`."""
        k, c = self.p.spring_stiffness, self.p.effective_damping
        n = len(self.links)
        # Rear-side frame of each joint: the previous link, or the retired link, or none.
        prev_rot = np.concatenate([np.eye(3)[None], state.rot[:-1]])
        prev_ang = np.concatenate([np.zeros((1, 3)), state.ang[:-1]])
        has_rear = np.ones(n, dtype=bool)
        if self.frozen is not None:
            prev_rot[0] = self.frozen
        else:
            has_rear[0] = False  # the free anchor pin at the fiber's start
        relative = np.einsum("kji,kjl->kil", prev_rot, state.rot)  # R_prev^T R
        phi = np.einsum("kij,kj->ki", prev_rot, _rotation_vector(relative))
        on_link = -k * phi - c * (state.ang - prev_ang)  # torque of joint i on links[i]
        on_link[~has_rear] = 0.0
        total = on_link.copy()
        total[:-1] -= on_link[1:]  # reaction on the link behind each joint
        if self.pin is not None:
            # The nozzle holds the top link vertical (identity orientation).
            total[-1] += -k * _rotation_vector(state.rot[-1:])[0] - c * state.ang[-1]
        return total

    def step(self) -> None:
        """Advance one time step: read, bond, retire, drive the nozzle, push torques, step."""
        p, sim = self.p, self.sim
        state = self.read_state()
        self._bond(state)
        if self.done:
            return
        if self.bonded - self.first > p.keep_bonded and len(self.links) > 2:
            self._retire_oldest(state)
            state = self.read_state()
        if self.pin is not None and self.sigma >= self.nozzle.length:
            self._cut()
        torques = self.bending_torques(state)
        for body, torque in zip(self.links, torques, strict=True):
            sim.applyExternalTorque(body, -1, torque.tolist(), self.pb.WORLD_FRAME)
        if self.pin is not None:
            self.sigma = min(self.sigma + p.speed * p.time_step, self.nozzle.length)
            xy = self.nozzle.at(self.sigma)
            sim.resetBasePositionAndOrientation(
                self.head, [xy[0], xy[1], p.head_height], [0.0, 0.0, 0.0, 1.0]
            )
        sim.stepSimulation()
        self.time += p.time_step
        if self.pin is not None:
            self._feed()

    def _feed(self) -> None:
        """Let fiber slide out of the nozzle while the pull exceeds the feed friction."""
        force = np.linalg.norm(self.sim.getConstraintState(self.pin))
        if force <= self.p.feed_tension:
            return
        if self.record.taut_arclength is None:
            self.record.taut_arclength = self.sigma
        self.slid += self.p.slip_ratio * self.p.speed * self.p.time_step
        if self.slid >= self.p.link_length:
            self._spawn(self.read_state())
        else:
            self.sim.changeConstraint(self.pin, jointChildPivot=list(self._pin_pivot()))

    def _bond(self, state: _State) -> None:
        """Bond touched-down, stopped links in fiber order."""
        rest = self.radius + _STOP_HEIGHT_MARGIN
        while self.bonded < self.p.max_links:
            i = self.bonded - self.first
            if i >= len(self.links) or (self.pin is not None and i == len(self.links) - 1):
                return  # the link in the nozzle never bonds
            if state.pos[i, 2] > rest or np.linalg.norm(state.lin[i]) > self.p.bond_speed:
                return
            self.record.extruder.append(self.nozzle.at(self.sigma))
            self.record.arclength.append(self.sigma)
            self.bonded += 1

    @property
    def done(self) -> bool:
        if self.bonded >= self.p.max_links:
            return True
        return self.pin is None and self.bonded == self.first + len(self.links)

    def finish(self) -> LaidFiber:
        """Collect the fiber: retired links' recorded ends plus the live bonded links."""
        state = self.read_state()
        for i in range(self.bonded - self.first):
            far_end = state.pos[i] + self.half * state.rot[i][:, 2]
            self.record.fiber[self.first + i] = far_end[:2].copy()
        count = self.bonded
        start = np.zeros((1, 2))
        fiber = np.concatenate([start, np.array([self.record.fiber[i] for i in range(count)])])
        extruder = np.concatenate([start, np.array(self.record.extruder).reshape(-1, 2)])
        arclength = np.concatenate([[0.0], np.array(self.record.arclength)])
        finished = self.pin is None and self.bonded == self.first + len(self.links)
        return LaidFiber(
            extruder=extruder,
            fiber=fiber,
            extruder_arclength=arclength,
            ran_out_of_fiber=not finished,
        )


@dataclass(frozen=True, eq=False)
class _State:
    """Live links' state, fiber order: positions, quaternions, rotations, velocities."""

    pos: np.ndarray  # (k, 3)
    quat: np.ndarray  # (k, 4)
    rot: np.ndarray  # (k, 3, 3)
    lin: np.ndarray  # (k, 3)
    ang: np.ndarray  # (k, 3)


def _run(path: np.ndarray, params: BulletParams) -> tuple[LaidFiber, float]:
    """Simulate one origin-based path. Returns the laid fiber and the anchor's knot."""
    pb = import_pybullet()
    nozzle = _Nozzle(path)
    deadline = time.monotonic() + params.wall_time_limit
    max_steps = int(math.ceil(params.time_limit / params.time_step))
    with _quiet_stdout():
        world = _FiberWorld(pb, params, nozzle)
        try:
            for count in range(max_steps + 1):
                if world.done:
                    break
                if count == max_steps:
                    raise BulletSimulationError(
                        f"time limit exceeded: {params.time_limit} s of simulated time"
                    )
                if count % 256 == 0 and time.monotonic() > deadline:
                    raise BulletSimulationError(
                        f"wall-clock limit exceeded: {params.wall_time_limit} s"
                    )
                world.step()
            laid = world.finish()
        finally:
            world.sim.close()
    taut = world.record.taut_arclength
    if taut is None:
        taut = laid.extruder_arclength[1] if len(laid.extruder_arclength) > 1 else 0.0
    return laid, min(taut, float(laid.extruder_arclength[min(1, laid.fiber.shape[0] - 1)]))


def _check_path(extruder_path: np.ndarray, params: BulletParams) -> np.ndarray:
    path = np.asarray(extruder_path, dtype=float)
    if path.ndim != 2 or path.shape[1] != 2 or path.shape[0] < 2:
        raise ValueError(f"extruder_path must have shape (n >= 2, 2), got {path.shape}")
    if not np.isfinite(path).all():
        raise ValueError("extruder_path has non-finite values")
    if np.hypot(*np.diff(path, axis=0).T).sum() < params.link_length:
        raise ValueError(f"extruder_path is shorter than one link ({params.link_length})")
    return path


def _lay(path: np.ndarray, params: BulletParams) -> tuple[LaidFiber, float]:
    start = path[0].copy()
    laid, taut = _run(path - start, params)
    if laid.fiber.shape[0] < 2:
        raise BulletSimulationError("no link bonded")
    shifted = LaidFiber(
        extruder=laid.extruder + start,
        fiber=laid.fiber + start,
        extruder_arclength=laid.extruder_arclength,
        ran_out_of_fiber=laid.ran_out_of_fiber,
    )
    return shifted, taut


def lay_fiber_bullet(extruder_path: np.ndarray, params: BulletParams) -> LaidFiber:
    """Lay fiber along one commanded extruder path with the Bullet simulator.

    Args:
        extruder_path: commanded nozzle path, `(n, 2)`, n >= 2. It is translated to start at
            the origin for the simulation and the result is translated back.
        params: simulator parameters.

    Returns:
        The laid fiber, index-paired with the nozzle positions at which each link bonded
        (see the module docstring).

    Raises:
        ValueError: if the path is not `(n, 2)`, not finite, or shorter than one link.
        BulletSimulationError: if the run exceeds its time limits or goes non-finite.
        ImportError: if pybullet is not installed.
    """
    return _lay(_check_path(extruder_path, params), params)[0]


def touchdown_at_design_points(
    laid: LaidFiber, taut_arclength: float, design_arclength: np.ndarray
) -> np.ndarray:
    """Touchdown point at each design point's nozzle arc length (the fixed-size contract).

    Args:
        laid: a laid fiber with k rows (row 0 the anchor).
        taut_arclength: nozzle arc length at which the anchor stops being the touchdown.
        design_arclength: nozzle arc length of each design point, `(n,)`.

    Returns:
        Touchdown points `(n, 2)`, interpolated linearly in nozzle arc length between the
        bonding events; the anchor before ``taut_arclength`` and the fiber end after the last
        event.
    """
    knots = laid.extruder_arclength.copy()
    knots[0] = min(taut_arclength, knots[1]) if knots.size > 1 else taut_arclength
    last = knots.size - 1
    # side="right": at a knot shared by several events, take the latest event.
    after = np.searchsorted(knots, design_arclength, side="right")
    lo = np.clip(after - 1, 0, last)
    hi = np.clip(after, 0, last)
    gap = knots[hi] - knots[lo]
    frac = np.clip((design_arclength - knots[lo]) / np.where(gap > 0, gap, 1.0), 0.0, 1.0)
    frac = np.where(gap > 0, frac, 0.0)[:, None]
    return laid.fiber[lo] + frac * (laid.fiber[hi] - laid.fiber[lo])


def simulate_paths_bullet(
    paths: np.ndarray, params: BulletParams | Sequence[BulletParams]
) -> np.ndarray:
    """The Bullet realization U: extruder paths -> paired fiber points (fixed-size contract).

    The contract is that of ``leash.simulate_paths``; paths run one after another in this
    process.

    Args:
        paths: commanded extruder paths, `(b, n, 2)`, n >= 2. Each row is one complete print.
        params: one parameter set for all paths, or one per path (length b).

    Returns:
        u, `(b, n, 2)`: ``u[p, i]`` is the touchdown point when the nozzle is at
        ``paths[p, i]`` and ``u[p, -1]`` is the end of the laid fiber. Rows with non-finite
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
    import_pybullet()  # fail early with the install hint
    u = np.full(paths.shape, np.nan)
    for row, (path, p) in enumerate(zip(paths, params_list, strict=True)):
        try:
            path = _check_path(path, p)
            laid, taut = _lay(path, p)
        except (ValueError, BulletSimulationError):
            continue  # no realization: the row stays NaN
        arclength = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(path, axis=0).T))])
        u[row] = touchdown_at_design_points(laid, taut, arclength)
    return u
