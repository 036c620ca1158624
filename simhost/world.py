"""The physical side of the simulated arena: a pymunk space with walls, obstacles and robots.

Robots are dynamic circles dragged by a kinematic control body through a PivotJoint (linear
velocity) and a GearJoint (turn rate), as in pymunk's tank example: `max_bias = 0` so the joints
only match velocities and never pull back, `max_force` is the traction. A robot therefore stops
at a wall or at another robot instead of passing through it, and can shove a robot only as
hard as its motors allow (two equal robots pushing head-on stall).

Units: mm, seconds, radians; the arena's origin is its top-left corner, y down, a heading is
measured from +x towards +y (clockwise on screen). One control tick is one physics step of
dt = 1 / TICK_HZ, single-threaded, bodies in a fixed insertion order: the same start gives the
same trajectory bit for bit.

State crosses between pymunk and numpy through `pymunk.batch` (one read and one write per tick,
not per-body properties). Space iteration order is robots, then control bodies, then the static
body; the constructor checks it.

Must not import tools or firmware (this module knows nothing of controllers).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pymunk
import pymunk.batch as pbatch

from hal.contract import TICK_HZ

_FIELDS_ALL = (
    pbatch.BodyFields.POSITION
    | pbatch.BodyFields.ANGLE
    | pbatch.BodyFields.VELOCITY
    | pbatch.BodyFields.ANGULAR_VELOCITY
)
_FIELDS_VEL = pbatch.BodyFields.VELOCITY | pbatch.BodyFields.ANGULAR_VELOCITY

# pymunk.batch's own functions, called through the library it wraps: each wrapper call builds a
# CFFI struct and a buffer object (a few microseconds a tick at eight robots, a fifth of the
# physics). Made once per world here instead; without them (another pymunk), the wrappers.
try:
    from pymunk._chipmunk import ffi as _ffi, lib as _lib

    _GET_FN = _ffi.addressof(_lib, "pmSpaceBodyGetIteratorFuncBatched")
    _SET_FN = _ffi.addressof(_lib, "pmSpaceBodySetIteratorFuncBatched")
    if _ffi.sizeof("cpFloat") != 8:
        raise ImportError("cpFloat is not a double")
except (ImportError, AttributeError):  # pragma: no cover - a pymunk without these internals
    _lib = None

#: Wall segments are this thick (mm); their inner faces lie exactly on the arena's edges.
WALL_RADIUS_MM = 5.0
#: Robot mass (arbitrary unit) and the joints' force limits, in mass * mm / s^2. Traction must
#: be able to reach full speed within one tick (60 mm/s in 1/30 s is 1,800), and no more than
#: that by much: a far stronger joint overpowers the contact solver and robots pushing head-on
#: sink into each other (8 mm at 20,000; one step's travel, 4 mm, at 3,000, then they part).
ROBOT_MASS = 1.0
TRACTION_FORCE = 3000.0
TRACTION_TORQUE = 2_000_000.0


@dataclass(frozen=True)
class CircleObstacle:
    """A static disc: centre (x_mm, y_mm), radius_mm."""

    x_mm: float
    y_mm: float
    radius_mm: float

    def distance(self, px: np.ndarray, py: np.ndarray) -> np.ndarray:
        """Distance (mm) from points to the disc's outline; negative inside."""
        return np.hypot(np.asarray(px) - self.x_mm, np.asarray(py) - self.y_mm) - self.radius_mm


@dataclass(frozen=True)
class BoxObstacle:
    """A static rectangle centred at (x_mm, y_mm), rotated by angle_deg (clockwise on screen)."""

    x_mm: float
    y_mm: float
    width_mm: float
    height_mm: float
    angle_deg: float = 0.0

    def distance(self, px: np.ndarray, py: np.ndarray) -> np.ndarray:
        """Distance (mm) from points to the box's outline; 0 inside."""
        a = math.radians(self.angle_deg)
        ca, sa = math.cos(a), math.sin(a)
        dx, dy = np.asarray(px) - self.x_mm, np.asarray(py) - self.y_mm
        lx = dx * ca + dy * sa
        ly = -dx * sa + dy * ca
        ox = np.maximum(np.abs(lx) - self.width_mm / 2.0, 0.0)
        oy = np.maximum(np.abs(ly) - self.height_mm / 2.0, 0.0)
        return np.hypot(ox, oy)

    def corners(self) -> list[tuple[float, float]]:
        """The four corners in arena coordinates, in order around the box."""
        a = math.radians(self.angle_deg)
        ca, sa = math.cos(a), math.sin(a)
        hw, hh = self.width_mm / 2.0, self.height_mm / 2.0
        out = []
        for lx, ly in ((-hw, -hh), (hw, -hh), (hw, hh), (-hw, hh)):
            out.append((self.x_mm + lx * ca - ly * sa, self.y_mm + lx * sa + ly * ca))
        return out


Obstacle = CircleObstacle | BoxObstacle


class World:
    """Arena walls, static obstacles and `n` robot bodies, stepped one control tick at a time.

    :param width_mm, height_mm: the arena's inner size.
    :param robot_radius_mm: the robots' physical radius (the body, not the coverage disc).
    :param start_xy: [n, 2] start positions in mm; `start_heading`: [n] radians.
    :param obstacles: static circles and boxes.
    """

    def __init__(
        self,
        width_mm: float,
        height_mm: float,
        robot_radius_mm: float,
        start_xy: np.ndarray,
        start_heading: np.ndarray,
        obstacles: tuple[Obstacle, ...] = (),
    ) -> None:
        self.width_mm = float(width_mm)
        self.height_mm = float(height_mm)
        self.robot_radius_mm = float(robot_radius_mm)
        self.obstacles = tuple(obstacles)
        self.n = int(len(start_xy))
        self.dt = 1.0 / TICK_HZ
        space = pymunk.Space()
        space.gravity = (0.0, 0.0)
        space.iterations = 10
        self.space = space
        self._add_walls()
        for ob in self.obstacles:
            self._add_obstacle(ob)

        self.bodies: list[pymunk.Body] = []
        self.controls: list[pymunk.Body] = []
        moment = pymunk.moment_for_circle(ROBOT_MASS, 0.0, self.robot_radius_mm)
        for k in range(self.n):
            body = pymunk.Body(ROBOT_MASS, moment)
            body.position = (float(start_xy[k, 0]), float(start_xy[k, 1]))
            body.angle = float(start_heading[k])
            shape = pymunk.Circle(body, self.robot_radius_mm)
            shape.friction = 0.0  # sliding contact: robots glide along walls and each other
            shape.elasticity = 0.0
            space.add(body, shape)
            self.bodies.append(body)
        for k in range(self.n):
            control = pymunk.Body(body_type=pymunk.Body.KINEMATIC)
            control.position = self.bodies[k].position
            control.angle = self.bodies[k].angle
            pivot = pymunk.PivotJoint(control, self.bodies[k], (0.0, 0.0), (0.0, 0.0))
            pivot.max_bias = 0.0
            pivot.max_force = TRACTION_FORCE
            gear = pymunk.GearJoint(control, self.bodies[k], 0.0, 1.0)
            gear.max_bias = 0.0
            gear.max_force = TRACTION_TORQUE
            space.add(control, pivot, gear)
            self.controls.append(control)

        self._buf = pbatch.Buffer()
        self._direct = False  # True once the batch calls go straight to pymunk's library
        self._check_order()
        n_bodies = len(self._read())
        # One write buffer, reused every tick: robots' own velocities, then the commands.
        self._vel = np.zeros((n_bodies, 3), dtype=np.float64)
        self._vel_buf = pbatch.Buffer()
        self._vel_buf.set_float_buf(self._vel.reshape(-1))
        n = self.n
        # Views made once: the robots' rows, and the control bodies' vx, vy and w columns.
        self._vel_robots = self._vel[:n]
        self._vel_cx = self._vel[n : 2 * n, 0]
        self._vel_cy = self._vel[n : 2 * n, 1]
        self._vel_cw = self._vel[n : 2 * n, 2]
        self.state = np.zeros((self.n, 6), dtype=np.float64)
        self._state_vel = self.state[:, 3:6]
        self._heading = self.state[:, 2]
        self._xy = self.state[:, 0:2]
        self._xy_buf = np.zeros((self.n, 2), dtype=np.float64)
        if _lib is not None:
            self._cspace = space._space
            self._get_data = _ffi.new("pmBatchedData *")
            self._get_data.fields = _FIELDS_ALL.value
            self._get_data.floatArray = self._buf._float_arr
            self._get_data.intArray = self._buf._int_arr
            self._set_data = _ffi.new("pmBatchedData *")
            self._set_data.fields = _FIELDS_VEL.value
            self._set_data.floatArray = self._vel_buf._float_arr
            self._set_data.intArray = self._vel_buf._int_arr
            self._read_ptr = None
            self._read_view = None
            self._read_robots = None
            self._direct = True
        self.refresh()

    # -- construction --------------------------------------------------------------------

    def _add_walls(self) -> None:
        w, h, r = self.width_mm, self.height_mm, WALL_RADIUS_MM
        sb = self.space.static_body
        segs = (
            ((-r, -r), (w + r, -r)),
            ((w + r, -r), (w + r, h + r)),
            ((w + r, h + r), (-r, h + r)),
            ((-r, h + r), (-r, -r)),
        )
        for a, b in segs:
            s = pymunk.Segment(sb, a, b, r)
            s.friction = 0.0
            self.space.add(s)

    def _add_obstacle(self, ob: Obstacle) -> None:
        sb = self.space.static_body
        if isinstance(ob, CircleObstacle):
            s: pymunk.Shape = pymunk.Circle(sb, ob.radius_mm, (ob.x_mm, ob.y_mm))
        else:
            s = pymunk.Poly(sb, ob.corners())
        s.friction = 0.0
        self.space.add(s)

    def _read(self) -> np.ndarray:
        """Every body's x, y, angle, vx, vy, w, [bodies, 6]: a view of pymunk's buffer, valid
        until the next read."""
        if not self._direct:
            self._buf.clear()
            pbatch.get_space_bodies(self.space, _FIELDS_ALL, self._buf)
            return np.frombuffer(self._buf.float_buf(), dtype=np.float64).reshape(-1, 6)
        fa = self._buf._float_arr
        fa.num = 0
        _lib.cpSpaceEachBody(self._cspace, _GET_FN, self._get_data)
        if fa.arr != self._read_ptr or self._read_view.size != fa.num:  # first read, or pymunk moved it
            self._read_ptr = fa.arr
            self._read_view = np.frombuffer(_ffi.buffer(fa.arr, 8 * fa.num), dtype=np.float64).reshape(-1, 6)
            self._read_robots = self._read_view[: self.n]
        return self._read_view

    def _write_velocities(self) -> None:
        """Set every body's velocity and turn rate from `_vel` (pymunk.batch.set_space_bodies)."""
        if not self._direct:
            pbatch.set_space_bodies(self.space, _FIELDS_VEL, self._vel_buf)
            return
        fa = self._vel_buf._float_arr
        num = fa.num
        fa.num = 0  # the setter reads from the start and counts up
        _lib.cpSpaceEachBody(self._cspace, _SET_FN, self._set_data)
        fa.num = num

    def _check_order(self) -> None:
        self._buf.clear()
        pbatch.get_space_bodies(self.space, pbatch.BodyFields.BODY_ID, self._buf)
        ids = np.frombuffer(self._buf.int_buf(), dtype=np.uintp)
        want = [b.id for b in self.bodies] + [c.id for c in self.controls]
        if list(ids[: 2 * self.n]) != want:
            raise RuntimeError("pymunk iterates bodies in an unexpected order; batch I/O would mix robots up")

    # -- per tick ------------------------------------------------------------------------

    def refresh(self) -> None:
        """Copy every robot's x, y, angle, vx, vy, w from pymunk into `self.state` [n, 6]."""
        if self._direct:
            self._read()
            self.state[...] = self._read_robots
        else:
            self.state[:] = self._read()[: self.n]

    @property
    def xy(self) -> np.ndarray:
        """[n, 2] robot centres in mm (a view of `state`)."""
        return self.state[:, 0:2]

    @property
    def heading(self) -> np.ndarray:
        """[n] robot headings in radians, unwrapped (a view of `state`)."""
        return self.state[:, 2]

    def xy_contiguous(self) -> np.ndarray:
        """`xy` copied into a C-contiguous buffer: x0, y0, x1, y1, ... as float64 (what the trace
        hash reads). The buffer is reused: valid until the next call."""
        np.copyto(self._xy_buf, self._xy)
        return self._xy_buf

    def step(self, v_mm_s: np.ndarray, w_rad_s: np.ndarray) -> None:
        """Drive every robot with forward speed v (mm/s) and turn rate w (rad/s) for one tick.

        The control body moves along the robot's current heading; the joints drag the robot
        with it as far as walls and other robots allow. Then `state` is refreshed.
        """
        heading = self._heading
        # The robots' own velocities go back unchanged (the batch write covers every body).
        self._vel_robots[...] = self._state_vel
        np.multiply(v_mm_s, np.cos(heading), out=self._vel_cx)
        np.multiply(v_mm_s, np.sin(heading), out=self._vel_cy)
        self._vel_cw[...] = w_rad_s
        self._write_velocities()
        self.space.step(self.dt)
        self.refresh()
