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
not per-body properties). The batch API is marked experimental and its record layout has changed
(pymunk 7.4 packs the angle before the position), so the field offsets are asked of
`pymunk.batch.get_body_layout` where it exists and taken from the order documented before 7.4
where it does not (`batch_layout`). Space iteration order is robots, then control bodies, then
the static body. The constructor checks both, the order by body id and the layout by one batch
write and one batch read compared with the bodies' own properties, and refuses to build a world
(`InitError`, one line naming the pymunk version) when either differs: wrong offsets would put
every robot's x in its angle and give a plausible-looking but wrong run.

Why one module of about 520 lines: the check of pymunk's batch layout (above) lives beside the
world that depends on it, and `advance_all` (many worlds stepped with the same library calls) beside
`World.advance`, whose calls it repeats.

Must not import tools or firmware (this module knows nothing of controllers).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import pymunk
import pymunk.batch as pbatch

from hal.contract import TICK_HZ
from hal.errors import InitError

_FIELDS_ALL = (
    pbatch.BodyFields.POSITION
    | pbatch.BodyFields.ANGLE
    | pbatch.BodyFields.VELOCITY
    | pbatch.BodyFields.ANGULAR_VELOCITY
)
_FIELDS_VEL = pbatch.BodyFields.VELOCITY | pbatch.BodyFields.ANGULAR_VELOCITY

#: The float record order that pymunk 7.0-7.3 packed (its BodyFields declaration order; those
#: releases have no get_body_layout). BODY_ID goes to the integer buffer and takes no float slot.
_PRE_7_4_FLOAT_ORDER = (
    (pbatch.BodyFields.POSITION, 2),
    (pbatch.BodyFields.ANGLE, 1),
    (pbatch.BodyFields.VELOCITY, 2),
    (pbatch.BodyFields.ANGULAR_VELOCITY, 1),
    (pbatch.BodyFields.FORCE, 2),
    (pbatch.BodyFields.TORQUE, 1),
)


def batch_layout(fields: pbatch.BodyFields) -> tuple[dict[pbatch.BodyFields, int], int]:
    """Where each selected body field starts in a `pymunk.batch` float record, and the record's
    length in floats: ({field: offset}, stride).

    Asked of `pymunk.batch.get_body_layout` (pymunk 7.4 and later); before it existed, the
    order those releases documented. `World` checks the answer against real bodies.
    """
    get_layout = getattr(pbatch, "get_body_layout", None)
    if get_layout is not None:
        layout = get_layout(fields)
        offsets = {f: int(off) for f, (off, _size) in layout.fields.items() if f != pbatch.BodyFields.BODY_ID}
        return offsets, int(layout.float_stride)
    offsets, stride = {}, 0
    for field, size in _PRE_7_4_FLOAT_ORDER:
        if field in fields:
            offsets[field] = stride
            stride += size
    return offsets, stride


def pymunk_versions() -> str:
    """'pymunk 7.4.0 (Chipmunk 2.4.1-...)': what an error about pymunk's behaviour names."""
    return f"pymunk {pymunk.version} (Chipmunk {getattr(pymunk, 'chipmunk_version', '?')})"

# pymunk.batch's own functions, called through the library it wraps: each wrapper call builds a
# CFFI struct and a buffer object (a few microseconds a tick at eight robots, a fifth of the
# physics). Made once per world here instead; without them (another pymunk), the wrappers.
try:
    from pymunk._chipmunk import ffi as _ffi, lib as _lib  # type: ignore[import-not-found]

    _GET_FN = _ffi.addressof(_lib, "pmSpaceBodyGetIteratorFuncBatched")
    _SET_FN = _ffi.addressof(_lib, "pmSpaceBodySetIteratorFuncBatched")
    if _ffi.sizeof("cpFloat") != 8:
        raise ImportError("cpFloat is not a double")
    _EACH_BODY, _SPACE_STEP = _lib.cpSpaceEachBody, _lib.cpSpaceStep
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
    :param fast_path: call pymunk's batch iterators in its library directly (a fifth of the
        physics time at eight robots) where this pymunk has them; False uses the public
        `pymunk.batch` functions. Both give the same numbers and pass the same check.
    :raises InitError: pymunk's batch I/O does not match its bodies (see `_verify_batch_io`).
    """

    def __init__(
        self,
        width_mm: float,
        height_mm: float,
        robot_radius_mm: float,
        start_xy: np.ndarray,
        start_heading: np.ndarray,
        obstacles: tuple[Obstacle, ...] = (),
        *,
        fast_path: bool = True,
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
        # Every body the batch calls visit, the static body included: the write buffer must
        # hold a record for each, or the setter reads past its end.
        n_bodies = self._check_order()
        # Column offsets of pymunk's records, asked for once; `_verify_batch_io` proves them.
        read_off, self._read_stride = batch_layout(_FIELDS_ALL)
        write_off, write_stride = batch_layout(_FIELDS_VEL)
        F = pbatch.BodyFields
        pos, ang, vel, angv = read_off[F.POSITION], read_off[F.ANGLE], read_off[F.VELOCITY], read_off[F.ANGULAR_VELOCITY]
        #: state column j comes from read column _state_cols[j]: x, y, angle, vx, vy, w.
        self._state_cols = np.array([pos, pos + 1, ang, vel, vel + 1, angv], dtype=np.intp)
        self._state_cols_identity = self._read_stride == 6 and bool(np.all(self._state_cols == np.arange(6)))
        #: The same as one flat gather, state.ravel()[m] = records.ravel()[_state_idx[m]]: one
        #: contiguous take, 1.1 against 1.6 us at 8 robots (24 against 57 us at 4,096) for
        #: take(axis=1) of the reordered columns (pymunk 7.4 packs the angle first).
        self._state_idx = (np.arange(self.n, dtype=np.intp)[:, None] * self._read_stride + self._state_cols).reshape(-1)
        # One write buffer, reused every tick: robots' own velocities, then the commands.
        self._vel_buf = pbatch.Buffer()
        #: The velocity record columns vx and w (vy follows vx).
        self._vel_cols = (write_off[F.VELOCITY], write_off[F.ANGULAR_VELOCITY])
        self.refreshes = 0
        self._bind_buffers(np.zeros((self.n, 6), dtype=np.float64),
                           np.zeros((n_bodies, write_stride), dtype=np.float64))
        self._xy_buf = np.zeros((self.n, 2), dtype=np.float64)
        self._direct = False  # True once the batch calls go straight to pymunk's library
        self._stepped = False  # the first step has gone through Space.step (_space_step)
        if _lib is not None and fast_path:
            self._cspace = space._space
            self._get_data = _ffi.new("pmBatchedData *")
            self._get_data.fields = _FIELDS_ALL.value
            self._get_data.floatArray = self._buf._float_arr
            self._get_data.intArray = self._buf._int_arr
            self._set_data = _ffi.new("pmBatchedData *")
            self._set_data.fields = _FIELDS_VEL.value
            self._set_data.floatArray = self._vel_buf._float_arr
            self._set_data.intArray = self._vel_buf._int_arr
            self._direct = True
        self._read_ptr: Any = None  # (fast path) where pymunk's read buffer was, and views of it
        self._read_view: Any = None
        self._read_robots: Any = None
        self._read_flat: Any = None
        #: (fast path, once stepped) what `advance_all` calls pymunk's library with: the space,
        #: the write's data and float array and its length, the read's data and float array, dt.
        self._io: tuple | None = None
        self._verify_batch_io()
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

    def _bind_buffers(self, state: np.ndarray, vel: np.ndarray) -> None:
        """Keep the robots' state [n, 6] in `state` and the velocity write records in `vel`
        [bodies, stride] (C-contiguous), and make the views the per-tick code uses of them."""
        self._vel = vel
        self._vel_buf.set_float_buf(vel.reshape(-1))
        wv, ww = self._vel_cols
        self._vel_vx, self._vel_vy, self._vel_w = vel[:, wv], vel[:, wv + 1], vel[:, ww]
        n = self.n
        # Views made once: the robots' vx, vy, w (one block where they are adjacent, as in every
        # pymunk so far), and the control bodies' vx, vy and w columns.
        self._vel_robots = vel[:n, wv : wv + 3] if ww == wv + 2 else None
        self._vel_cx = self._vel_vx[n : 2 * n]
        self._vel_cy = self._vel_vy[n : 2 * n]
        self._vel_cw = self._vel_w[n : 2 * n]
        self.state = state
        #: How many times `state` was refreshed from pymunk or rebound: (cos, sin) of the
        #: headings made at one count are those of the headings `step` finds at that count.
        self.refreshes += 1
        self._state_flat = state.reshape(-1)  # refresh() writes through it: it must be a view
        if not np.shares_memory(self._state_flat, state):
            raise ValueError("World: the state buffer must be C-contiguous (refresh writes through a flat view)")
        self._state_vel = state[:, 3:6]
        self._heading = state[:, 2]
        self._xy = state[:, 0:2]

    def share_buffers(self, state: np.ndarray, vel: np.ndarray) -> None:
        """Keep `state` and the velocity write records in the caller's arrays (blocks of one
        array over several worlds: `simhost.batch` writes every world's commands in one numpy
        call), the current values copied in. `state` is [n, 6] and `vel` shaped as `_vel`, both
        C-contiguous float64 views that outlive this world; then `advance()` steps the world."""
        if state.shape != self.state.shape or vel.shape != self._vel.shape or not vel.flags.c_contiguous:
            raise ValueError(f"share_buffers: want state {self.state.shape} and C-contiguous vel {self._vel.shape}")
        state[...] = self.state
        vel[...] = self._vel
        self._bind_buffers(state, vel)
        if self._direct:
            self._set_data.floatArray = self._vel_buf._float_arr

    def advance(self, refresh: bool = True) -> np.ndarray | None:
        """One physics step with the velocity records as they stand (the caller wrote them: see
        `share_buffers`), then `state` refreshed: `step` without its own writes. refresh=False
        leaves `state` as it was and returns the robots' batch records instead ([n, stride] in
        pymunk's layout, `_state_cols` maps them; valid until the next read), for a caller that
        gathers many worlds' records into their states in one call."""
        self._write_velocities()
        self._space_step()
        if refresh:
            self.refresh()
            return None
        rec = self._read()
        return self._read_robots if self._direct else rec[: self.n]

    def _space_step(self) -> None:
        """One pymunk step of dt."""
        if self._direct and self._stepped:
            # Space.step's own work around cpSpaceStep (checking new bodies' masses, adding what
            # a callback queued) has nothing to do once the first step is past: this world adds
            # no bodies and has no callbacks. The same call, a microsecond and a half less a tick.
            _lib.cpSpaceStep(self._cspace, self.dt)
        else:
            self.space.step(self.dt)
            self._stepped = True
            if self._direct:
                self._io = (self._cspace, self._set_data, self._vel_buf._float_arr, self._vel_buf._float_arr.num,
                            self._get_data, self._buf._float_arr, self.dt)

    def _read(self) -> np.ndarray:
        """Every body's batch record, [bodies, stride] in pymunk's own layout (see
        `_state_cols`): a view of pymunk's buffer, valid until the next read."""
        stride = self._read_stride
        if not self._direct:
            self._buf.clear()
            pbatch.get_space_bodies(self.space, _FIELDS_ALL, self._buf)
            return np.frombuffer(self._buf.float_buf(), dtype=np.float64).reshape(-1, stride)
        fa = self._buf._float_arr
        fa.num = 0
        _lib.cpSpaceEachBody(self._cspace, _GET_FN, self._get_data)
        if fa.arr != self._read_ptr or self._read_view.size != fa.num:  # first read, or pymunk moved it
            self._bind_read(fa)
        return self._read_view

    def _bind_read(self, fa: Any) -> None:
        """(fast path) Views of pymunk's read buffer where it is now: after the first read, or a
        read that found it moved."""
        stride = self._read_stride
        self._read_ptr = fa.arr
        self._read_view = np.frombuffer(_ffi.buffer(fa.arr, 8 * fa.num), dtype=np.float64).reshape(-1, stride)
        self._read_robots = self._read_view[: self.n]
        self._read_flat = self._read_view.reshape(-1)[: self.n * stride]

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

    def _check_order(self) -> int:
        """Check that batch records come robots first, then control bodies; return how many bodies
        the batch calls visit."""
        self._buf.clear()
        pbatch.get_space_bodies(self.space, pbatch.BodyFields.BODY_ID, self._buf)
        ids = np.frombuffer(self._buf.int_buf(), dtype=np.uintp)
        want = [b.id for b in self.bodies] + [c.id for c in self.controls]
        if list(ids[: 2 * self.n]) != want:
            raise InitError(
                f"{pymunk_versions()}: pymunk.batch iterates bodies in an unexpected order, so batch I/O "
                "would mix robots up; install the pymunk in the lock (make install)"
            )
        return len(ids)

    def _verify_batch_io(self) -> None:
        """One batch write and one batch read, compared with the bodies' own properties.

        Distinct probe velocities go in through the batch write (every body is new and at rest,
        so zeros written back afterwards restore it exactly); then every body's position, angle,
        velocity and turn rate as the batch read packs them must equal its properties.
        :raises InitError: in one line, naming the pymunk version and the first field that differs.
        """
        bodies = self.bodies + self.controls  # the static body's record (last) stays at zero
        m = len(bodies)
        k = np.arange(m, dtype=np.float64)
        self._vel_vx[:m] = 1000.0 + k
        self._vel_vy[:m] = -2000.0 - k
        self._vel_w[:m] = (k + 1.0) / 64.0
        self._write_velocities()
        for i, body in enumerate(bodies):
            got = (body.velocity.x, body.velocity.y, body.angular_velocity)
            want = (self._vel_vx[i], self._vel_vy[i], self._vel_w[i])
            for name, g, w in zip(("velocity.x", "velocity.y", "angular_velocity"), got, want):
                if g != w:
                    self._layout_mismatch("write", name, i, float(g), float(w))
        rec = self._read()
        if rec.shape[0] != self._vel.shape[0]:
            self._layout_mismatch("read", "record count", 0, rec.shape[0], self._vel.shape[0])
        names = ("position.x", "position.y", "angle", "velocity.x", "velocity.y", "angular_velocity")
        for i, body in enumerate(bodies):
            want = (body.position.x, body.position.y, body.angle, body.velocity.x, body.velocity.y, body.angular_velocity)
            for j, name in enumerate(names):
                g = float(rec[i, self._state_cols[j]])
                if g != want[j]:
                    self._layout_mismatch("read", name, i, g, float(want[j]))
        self._vel[...] = 0.0
        self._write_velocities()
        for body in bodies:
            if body.velocity.x != 0.0 or body.velocity.y != 0.0 or body.angular_velocity != 0.0:
                self._layout_mismatch("write", "velocity after reset", bodies.index(body), body.velocity, 0.0)

    def _layout_mismatch(self, direction: str, name: str, index: int, got: object, want: object) -> None:
        path = "pymunk's library directly" if self._direct else "pymunk.batch"
        raise InitError(
            f"{pymunk_versions()}: a batch {direction} through {path} disagrees with the bodies' own "
            f"properties ({name} of body {index}: batch {got!r}, body {want!r}); the batch record layout "
            "changed: install the pymunk in the lock (make install) or report it"
        )

    # -- per tick ------------------------------------------------------------------------

    def refresh(self) -> None:
        """Copy every robot's x, y, angle, vx, vy, w from pymunk into `self.state` [n, 6]."""
        self.refreshes += 1
        rec = self._read()
        if self._state_cols_identity:
            self.state[...] = self._read_robots if self._direct else rec[: self.n]
        else:
            flat = self._read_flat if self._direct else rec.reshape(-1)[: self.n * self._read_stride]
            np.take(flat, self._state_idx, out=self._state_flat)

    @property
    def xy(self) -> np.ndarray:
        """[n, 2] robot centres in mm (a view of `state`)."""
        return self.state[:, 0:2]

    @property
    def heading(self) -> np.ndarray:
        """[n] robot headings in radians, unwrapped (a view of `state`)."""
        return self.state[:, 2]

    def heading_trig(self) -> tuple[np.ndarray, np.ndarray]:
        """(cos, sin) of the headings as they stand, new [n] arrays: what `step` drives the
        control bodies along."""
        heading = self._heading
        return np.cos(heading), np.sin(heading)

    def xy_contiguous(self) -> np.ndarray:
        """`xy` copied into a C-contiguous buffer: x0, y0, x1, y1, ... as float64 (what the trace
        hash reads). The buffer is reused: valid until the next call."""
        np.copyto(self._xy_buf, self._xy)
        return self._xy_buf

    def step(self, v_mm_s: np.ndarray, w_rad_s: np.ndarray, trig: tuple | None = None) -> None:
        """Drive every robot with forward speed v (mm/s) and turn rate w (rad/s) for one tick.

        The control body moves along the robot's current heading; the joints drag the robot
        with it as far as walls and other robots allow. Then `state` is refreshed.

        :param trig: (cos, sin) of the current headings, as `heading_trig` made them since the
            last refresh (`simhost.sim.Simulation` shares them with the sensor frame); None
            computes them here.
        """
        # The robots' own velocities go back unchanged (the batch write covers every body).
        if self._vel_robots is not None:
            self._vel_robots[...] = self._state_vel
        else:
            n = self.n
            self._vel_vx[:n] = self._state_vel[:, 0]
            self._vel_vy[:n] = self._state_vel[:, 1]
            self._vel_w[:n] = self._state_vel[:, 2]
        if trig is None:
            heading = self._heading
            cos, sin = np.cos(heading), np.sin(heading)
        else:
            cos, sin = trig
        np.multiply(v_mm_s, cos, out=self._vel_cx)
        np.multiply(v_mm_s, sin, out=self._vel_cy)
        self._vel_cw[...] = w_rad_s
        self._write_velocities()
        self._space_step()
        self.refresh()


def advance_all(worlds: list[World]) -> list[np.ndarray]:
    """`advance(refresh=False)` of every world in order, in one loop: the robots' batch records
    of each ([n, stride] views in pymunk's layout, valid until that world's next read).

    A world on the fast path that has stepped once is written, stepped and read here with the
    very calls `advance` makes (`_write_velocities`, `_space_step`, `_read`), without its three
    method calls and their attribute look-ups; any other world goes through `advance`."""
    out = []
    each, step, set_fn, get_fn = _EACH_BODY, _SPACE_STEP, _SET_FN, _GET_FN
    for w in worlds:
        io = w._io
        if io is None:
            out.append(w.advance(refresh=False))
            continue
        cspace, set_data, vfa, vnum, get_data, gfa, dt = io
        vfa.num = 0  # the setter reads from the start and counts up
        each(cspace, set_fn, set_data)
        vfa.num = vnum
        step(cspace, dt)
        gfa.num = 0
        each(cspace, get_fn, get_data)
        if gfa.arr != w._read_ptr or w._read_view.size != gfa.num:  # pymunk moved its buffer
            w._bind_read(gfa)
        out.append(w._read_robots)
    return out
