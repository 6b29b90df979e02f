"""One pymunk Space for all worlds: robot contacts against walls and nearby people.

Worlds are laid out side by side (each at its own offset) in a single Space, so one `space.step`
advances every world. Only the robots are dynamic. Each robot is driven the way Chipmunk's "tank"
example drives bodies: a kinematic control body moves at the commanded velocity and a pivot joint
(no position correction, bounded force) pulls the robot along, so the contact solver can stop or
deflect it (sliding along walls, being pushed by people). Setting the robot's velocity directly
would not work: Chipmunk integrates positions *before* solving contacts, so an overwritten
velocity throws the contact solution away and the robot walks into walls.

People are integrated by the crowd model in numpy; the K people nearest to each robot are
mirrored into kinematic "proxy" bodies each model step (a person farther than the reach of one
decision cannot touch the robot during it). Kinematic bodies push the robot and are not pushed
back: the crowd is non-reactive, as in the paper. Bodies are never added or removed after
construction, so the batched buffer order stays fixed.
"""

from __future__ import annotations

from collections import OrderedDict
from collections.abc import Hashable

import numpy as np
import pymunk
import pymunk.batch as pb

SPACING = 64.0  # metres between world origins (maps are <= ~30 m)
PROXY_PARK = np.array([-30.0, -30.0])
DRIVE_FORCE = 60.0  # N on a 1 kg robot: 2 m/s per 1/30 s step, yet weak against contacts
KEPT_MAPS = 16  # static shape sets kept per world (building a map's shapes costs ~1 ms)

ROBOT_TYPE, WALL_TYPE, PERSON_TYPE = 1, 2, 3


class PhysicsSpace:
    def __init__(self, num_worlds: int, proxies: int, robot_radius: float) -> None:
        self.W, self.K = num_worlds, proxies
        self.space = pymunk.Space()
        self.space.collision_slop = 0.002  # the default (0.1) would let 10 cm of penetration pass
        self.space.iterations = 10
        cols = int(np.ceil(np.sqrt(num_worlds)))
        self.offset = np.array([[(i % cols) * SPACING, (i // cols) * SPACING] for i in range(num_worlds)], float)
        self.robots: list[pymunk.Body] = []
        self.robot_shapes: list[pymunk.Circle] = []
        self.controls: list[pymunk.Body] = []
        self.proxy_shapes: list[list[pymunk.Circle]] = []
        self.static_shapes: list[list[pymunk.Shape]] = [[] for _ in range(num_worlds)]
        self._kept_shapes: list[OrderedDict[Hashable, list[pymunk.Shape]]] = [OrderedDict() for _ in range(num_worlds)]
        for i in range(num_worlds):
            b = pymunk.Body(1.0, float("inf"))
            b.position = tuple(self.offset[i])
            s = pymunk.Circle(b, robot_radius)
            s.friction = 0.0  # slide along walls
            s.elasticity = 0.0
            s.collision_type = ROBOT_TYPE
            ctrl = pymunk.Body(body_type=pymunk.Body.KINEMATIC)
            ctrl.position = tuple(self.offset[i])
            joint = pymunk.PivotJoint(ctrl, b, (0, 0), (0, 0))
            joint.max_bias = 0.0  # match velocities only; never drag the robot back to the control body
            joint.max_force = DRIVE_FORCE
            self.space.add(b, s, ctrl, joint)
            self.robots.append(b)
            self.robot_shapes.append(s)
            self.controls.append(ctrl)
        proxy_bodies: list[list[pymunk.Body]] = []
        for i in range(num_worlds):
            row, bodies = [], []
            for _ in range(proxies):
                b = pymunk.Body(body_type=pymunk.Body.KINEMATIC)
                b.position = tuple(self.offset[i] + PROXY_PARK)
                s = pymunk.Circle(b, 0.25)
                s.friction = 0.0
                s.collision_type = PERSON_TYPE
                self.space.add(b, s)
                row.append(s)
                bodies.append(b)
            self.proxy_shapes.append(row)
            proxy_bodies.append(bodies)
        self.proxy_radius = np.full((num_worlds, proxies), 0.25)
        # A permanent far-away static shape: pymunk puts the static body into the body list with
        # its first shape, which would otherwise shift the buffer rows later.
        anchor = pymunk.Circle(self.space.static_body, 0.01, (-1e4, -1e4))
        self.space.add(anchor)
        # Map body ids to rows of the batched buffer (iteration order of cpSpaceEachBody).
        buf = pb.Buffer()
        pb.get_space_bodies(self.space, pb.BodyFields.BODY_ID, buf)
        order = {int(v): j for j, v in enumerate(np.frombuffer(buf.int_buf(), dtype=np.int64))}
        self.robot_rows = np.array([order[b.id] for b in self.robots])
        self.control_rows = np.array([order[b.id] for b in self.controls])
        self.proxy_rows = np.array([[order[b.id] for b in row] for row in proxy_bodies])
        self.data = np.zeros((len(order), 4))  # [x, y, vx, vy] per body, buffer order
        W, K = num_worlds, proxies
        # Views instead of fancy indexing when the rows follow the usual insertion pattern
        # (robot, control, robot, control, ..., proxies): saves ~10 us per model step.
        self._views = bool(
            np.array_equal(self.robot_rows, 2 * np.arange(W))
            and np.array_equal(self.control_rows, 2 * np.arange(W) + 1)
            and np.array_equal(self.proxy_rows.ravel(), 2 * W + np.arange(W * K))
        )
        if self._views:
            pair = self.data[: 2 * W].reshape(W, 2, 4)
            self._robot_view, self._ctrl_view = pair[:, 0], pair[:, 1]
            self._proxy_view = self.data[2 * W : 2 * W + W * K].reshape(W, K, 4)
        self._proxy_offset = np.repeat(self.offset[:, None, :], K, 1)
        self._fields = pb.BodyFields.POSITION | pb.BodyFields.VELOCITY
        self._set = pb.Buffer()
        self._get = pb.Buffer()
        self._read()

    def _read(self) -> None:
        self._get.clear()
        pb.get_space_bodies(self.space, self._fields, self._get)
        self.data.reshape(-1)[:] = np.frombuffer(self._get.float_buf(), dtype=np.float64)

    def set_geometry(self, i: int, boxes: np.ndarray, circles: np.ndarray, key: Hashable | None = None) -> None:
        """Replace world i's static shapes (local coordinates) and forget its contact history.

        Re-adding the robot's and proxies' shapes drops their cached arbiters (warm-start
        impulses), so an episode is not influenced by contacts of the previous one. With a `key`
        naming the geometry (a map), world i keeps the shapes of its last few maps and adds them
        back instead of building new ones.
        """
        if self.static_shapes[i]:
            self.space.remove(*self.static_shapes[i])
        moving = [self.robot_shapes[i], *self.proxy_shapes[i]]
        self.space.remove(*moving)
        self.space.add(*moving)
        kept = self._kept_shapes[i]
        if key is not None and key in kept:
            kept.move_to_end(key)
            shapes = kept[key]
        else:
            shapes = self._static_shapes(i, boxes, circles)
            if key is not None:
                kept[key] = shapes
                if len(kept) > KEPT_MAPS:
                    kept.popitem(last=False)
        self.space.add(*shapes)
        self.static_shapes[i] = shapes

    def _static_shapes(self, i: int, boxes: np.ndarray, circles: np.ndarray) -> list[pymunk.Shape]:
        """New static shapes of world i for boxes and circles in local coordinates."""
        ox, oy = self.offset[i]
        sb = self.space.static_body
        shapes: list[pymunk.Shape] = []
        for x0, y0, x1, y1 in boxes:
            shapes.append(
                pymunk.Poly(sb, [(ox + x0, oy + y0), (ox + x1, oy + y0), (ox + x1, oy + y1), (ox + x0, oy + y1)])
            )
        for cx, cy, r in circles:
            shapes.append(pymunk.Circle(sb, float(r), (ox + cx, oy + cy)))
        for s in shapes:
            s.friction = 0.0
            s.collision_type = WALL_TYPE
        return shapes

    def place_robots(self, idx: np.ndarray, pos: np.ndarray) -> None:
        """Teleport robots `idx` to local positions (n, 2), at rest (episode start, squeeze undo)."""
        self.data[self.robot_rows[idx], :2] = pos + self.offset[idx]
        self.data[self.robot_rows[idx], 2:] = 0.0

    def set_proxy_radius(self, radius: np.ndarray) -> None:
        changed = np.argwhere(np.abs(radius - self.proxy_radius) > 1e-9)
        for i, k in changed:
            self.proxy_shapes[i][k].unsafe_set_radius(float(radius[i, k]))
        self.proxy_radius[:] = radius

    def step(self, robot_cmd: np.ndarray, proxy_pos: np.ndarray, proxy_vel: np.ndarray, dt: float) -> np.ndarray:
        """One model step: commanded robot velocities (W, 2), proxies (W, K, 2) local.

        Returns the robots' local positions (W, 2) after the step.
        """
        d = self.data
        if self._views:
            self._ctrl_view[:, 2:] = robot_cmd
            np.add(proxy_pos, self._proxy_offset, out=self._proxy_view[..., :2])
            self._proxy_view[..., 2:] = proxy_vel
        else:
            d[self.control_rows, 2:] = robot_cmd
            d[self.proxy_rows, :2] = proxy_pos + self.offset[:, None, :]
            d[self.proxy_rows, 2:] = proxy_vel
        self._set.set_float_buf(d.reshape(-1))
        pb.set_space_bodies(self.space, self._fields, self._set)
        self.space.step(dt)
        self._read()
        if self._views:
            return self._robot_view[:, :2] - self.offset
        return d[self.robot_rows, :2] - self.offset
