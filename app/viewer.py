"""The 3D view of the landing sim: a viser scene (ground, van, pad, drone, trail) on its own port.

That port is bound to loopback (``VIEW_HOST``) whatever the app's ``--host``: browsers reach the
view only through the app's ``/view/`` proxy (``app/routes/view.py``), behind its sign-in and its
Host and Origin checks, and over TLS when the app serves TLS.

viser is a view (docs/architecture.md): the scene is built once from the MuJoCo model, one node
per body with its visual geoms as children, so moving the drone is one pose update. After that
only the drone's pose and its trail change; our own daemon thread pushes them at ``rate_hz``
inside ``server.atomic()``, so each tick reaches a browser as one message window.

The sim loop hands over the drone poses of each control step (``env.frames``: 4 poses at 42 Hz,
delivered together at 10.5 Hz). Showing only the newest would move the drone in 10.5 Hz jumps,
so the push thread plays the queued poses back at the rate they were simulated (``FramePlayer``),
about one control step behind the sim. The sim thread only appends to a queue under a lock.
"""

from __future__ import annotations

import math
import threading
import time
from collections import deque
from collections.abc import Iterable, Sequence
from typing import Self

import mujoco
import numpy as np
import viser

Pose = tuple[float, float, float, float, float, float, float]  # x, y, z, qw, qx, qy, qz

TRAIL_COLOR = (255, 200, 40)
#: The trail's colour by who flew that stretch (the HUD's colours: the person green, the agent blue).
TRAIL_COLORS = {"human": (47, 191, 113), "agent": (61, 139, 253), None: TRAIL_COLOR}
FOLLOW_HZ = 10.0
"""Camera moves per second per browser while following the drone."""
FRUSTUM_COLOR = (90, 170, 255)
#: Initial camera: behind the van (its nose points to +x) and above, looking at the space between
#: the pad and the start height (8 m above it), so that both are in view.
CAMERA_POSITION = (-11.0, -7.0, 9.0)
CAMERA_LOOK_AT = (0.0, 0.0, 3.5)
VIEW_HOST = "127.0.0.1"
"""Where viser listens, always: only the app's proxy connects to it."""


class FramePlayer:
    """Plays queued poses back at the rate they were simulated (no viser; the caller locks).

    Args:
        frame_hz: Rate at which the sim produced the poses (the autopilot's 42 Hz).
        max_backlog: Most poses left waiting after a tick; beyond it playback skips ahead, so the
            view never lags the sim by more than ``max_backlog / frame_hz`` s (e.g. when the sim
            runs faster than real time).
    """

    def __init__(self, frame_hz: float = 42.0, max_backlog: int = 12):
        if frame_hz <= 0 or max_backlog < 1:
            raise ValueError("frame_hz > 0 and max_backlog >= 1 required")
        self.frame_hz = frame_hz
        self.max_backlog = max_backlog
        self._pending: deque[Pose] = deque()
        self._credit = 0.0  # poses owed to the display, fractional
        self.skipped = 0

    def push(self, poses: Iterable[Pose], reset: bool = False) -> list[Pose]:
        """Queue ``poses``. ``reset`` (a new episode) drops the queue and returns the first pose
        for immediate display instead of animating a jump across the scene."""
        poses = list(poses)
        if reset:
            self._pending.clear()
            self._credit = 0.0
            self._pending.extend(poses[1:])
            return poses[:1]
        self._pending.extend(poses)
        return []

    def advance(self, elapsed: float) -> list[Pose]:
        """The poses that became due in ``elapsed`` seconds, oldest first (the newest is shown)."""
        if not self._pending:
            self._credit = 0.0  # do not bank time while waiting: the next batch would jump
            return []
        self._credit += elapsed * self.frame_hz
        n = min(int(self._credit), len(self._pending))
        self._credit -= n
        excess = len(self._pending) - n - self.max_backlog
        if excess > 0:
            n += excess
            self.skipped += excess
        return [self._pending.popleft() for _ in range(n)]

    def __len__(self) -> int:
        return len(self._pending)


def follow(camera_position, look_at, target) -> tuple[np.ndarray, np.ndarray]:
    """The camera moved so that it looks at ``target`` from where it looked at ``look_at``: the
    person's orbit and zoom are kept, only the whole view is carried along."""
    delta = np.asarray(target, np.float64) - np.asarray(look_at, np.float64)
    return np.asarray(camera_position, np.float64) + delta, np.asarray(target, np.float64)


class Trail:
    """The drone's path in this episode: points at least ``spacing`` apart, the last ``cap``,
    each with the colour of who flew to it (``TRAIL_COLORS``)."""

    def __init__(self, cap: int = 600, spacing: float = 0.05):
        self._points: deque[tuple[float, float, float]] = deque(maxlen=cap)
        self._colors: deque[tuple[int, int, int]] = deque(maxlen=cap)
        self._spacing2 = spacing * spacing
        self.version = 0  # bumped on every change, so the pusher redraws only when needed

    def add(self, x: float, y: float, z: float, color: tuple[int, int, int] = TRAIL_COLOR) -> None:
        if self._points:
            px, py, pz = self._points[-1]
            if (x - px) ** 2 + (y - py) ** 2 + (z - pz) ** 2 < self._spacing2:
                return
        self._points.append((x, y, z))
        self._colors.append(color)
        self.version += 1

    def clear(self) -> None:
        self._points.clear()
        self._colors.clear()
        self.version += 1

    def segments(self) -> np.ndarray:
        """(N - 1, 2, 3) float32 line segments joining consecutive points."""
        p = np.asarray(self._points, dtype=np.float32).reshape(-1, 3)
        return np.stack([p[:-1], p[1:]], axis=1)

    def colors(self) -> np.ndarray:
        """(N - 1, 2, 3) uint8: each segment in the colour of its end point (who flew there)."""
        c = np.asarray(self._colors, dtype=np.uint8).reshape(-1, 3)[1:]
        return np.stack([c, c], axis=1)

    def __len__(self) -> int:
        return len(self._points)


class Viewer:
    """The viser scene of the quadrotor landing task, fed with drone poses from the sim thread.

    Args:
        model: The task's MuJoCo model (static bodies, drone geoms and its cameras are read from it).
        port: Port asked for; viser moves to the next free one if it is taken (see ``port``).
        rate_hz: Push rate to the browsers.
        drone_body: Name of the moving body; by default the model's one free-joint body.
        frame_hz: Rate of the poses handed to ``update_many`` (the env's 42 Hz ``frames``).
        trail_hz: Most trail redraws per second.
        trail_points: Most points kept in the trail.
    """

    def __init__(
        self,
        model: mujoco.MjModel,
        port: int = 8080,
        rate_hz: float = 30.0,
        *,
        drone_body: str | None = None,
        frame_hz: float = 42.0,
        trail_hz: float = 4.0,
        trail_points: int = 600,
    ):
        if rate_hz <= 0 or trail_hz <= 0:
            raise ValueError("rate_hz and trail_hz must be > 0")
        self.model = model
        self.host = VIEW_HOST
        self.requested_port = port
        self.rate_hz = rate_hz
        self.trail_hz = trail_hz
        self._drone = _drone_body_id(model, drone_body)
        self.port: int | None = None
        self.server: viser.ViserServer | None = None
        #: Scene nodes by viser name ("/x2", "/vehicle/pad", "/trail", ...), for callers and tests.
        self.nodes: dict[str, viser.SceneNodeHandle] = {}
        self.drone_node: viser.FrameHandle | None = None  # the drone's frame; its geoms are children
        self._lock = threading.Lock()
        self._player = FramePlayer(frame_hz)
        self._trail = Trail(trail_points)
        self._latest: Pose | None = None  # newest pose due for display
        self._pose_version = 0
        self._traced_due = False  # a traced pose became due and is not pushed yet
        self._traced_push_time: float | None = None
        self._frames_in = 0
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._pushes = 0
        self._trail_pushes = 0
        self._push_times: deque[float] = deque()
        self._started_at = 0.0
        self.follow = True
        """The camera follows the drone (the default: an untrained agent flies out of a fixed
        view); the "follow the drone" checkbox in the view's panel turns it off and on."""
        self.follow_moves = 0

    # ---------------------------------------------------------------- lifecycle
    def start(self) -> Viewer:
        """Serve the scene and start the push thread; returns ``self``."""
        if self.server is not None:
            raise RuntimeError("viewer already started")
        self.server = viser.ViserServer(host=self.host, port=self.requested_port, verbose=False)
        self.port = self.server.get_port()  # the port actually bound (viser skips taken ones)
        self._build_scene()
        self._stop.clear()
        self._started_at = time.monotonic()
        self._thread = threading.Thread(target=self._run, name="viewer-push", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        """Stop the push thread and the viser server (frees the port). Idempotent."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            self._thread = None
        if self.server is not None:
            self.server.stop()
            self.server = None

    def __enter__(self) -> Self:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    # ---------------------------------------------------------------- sim-thread API
    def update(self, position: Sequence[float], wxyz: Sequence[float], new_episode: bool = False) -> None:
        """Queue one drone pose (world position, quaternion w x y z). Cheap and non-blocking."""
        self.update_many([(*position, *wxyz)], new_episode=new_episode)

    def update_many(self, frames: Iterable[Sequence[float]], new_episode: bool = False,
                    controller: str | None = None, traced: bool = False) -> None:
        """Queue the poses ``(x, y, z, qw, qx, qy, qz)`` of one control step (``env.frames``),
        flown by ``controller`` ("human", "agent"; None: unknown), whose colour the trail takes.

        ``new_episode=True`` clears the trail and shows the first pose at once. ``traced=True``
        stamps the wall time at which the first of these poses is sent to the browsers
        (``stats()["traced_push_time"]``: the sim's first motion, for ``col bench browser``).
        """
        poses = [tuple(float(v) for v in f) for f in frames]
        if any(len(p) != 7 for p in poses):
            raise ValueError("each frame must be (x, y, z, qw, qx, qy, qz)")
        color = TRAIL_COLORS.get(controller, TRAIL_COLOR)
        with self._lock:
            self._frames_in += len(poses)
            if traced:
                self._traced_push_time = None
            queued = [(p, color, traced and i == 0) for i, p in enumerate(poses)]
            shown = self._player.push(queued, reset=new_episode)
            if new_episode:
                self._trail.clear()
            self._show(shown)

    def stats(self) -> dict:
        """Pushes done, measured push rate (Hz, over the last 2 s), clients connected, and more."""
        now = time.monotonic()
        with self._lock:
            window = min(2.0, now - self._started_at) if self._started_at else 0.0
            recent = sum(1 for t in self._push_times if t > now - 2.0)
            out = {
                "pushes": self._pushes,
                "push_hz": recent / window if window > 0 else 0.0,
                "trail_pushes": self._trail_pushes,
                "trail_points": len(self._trail),
                "frames_in": self._frames_in,
                "frames_skipped": self._player.skipped,
                "backlog": len(self._player),
                "traced_push_time": self._traced_push_time,
                "drone_node": self.drone_node.name if self.drone_node is not None else None,
            }
        server = self.server
        out["clients"] = len(server.get_clients()) if server is not None else 0
        out["port"] = self.port
        return out

    # ---------------------------------------------------------------- push thread
    def _show(self, poses: list[tuple[Pose, tuple[int, int, int], bool]]) -> None:
        """Make the newest of ``poses`` (each with its trail colour and whether it is traced) the
        one to display and add them all to the trail (locked)."""
        for p, color, traced in poses:
            self._trail.add(p[0], p[1], p[2], color)
            self._traced_due |= traced
        if poses:
            self._latest = poses[-1][0]
            self._pose_version += 1

    def _run(self) -> None:
        period = 1.0 / self.rate_hz
        last = next_tick = time.monotonic()
        pushed_pose, pushed_trail, last_trail, last_follow = 0, 0, -math.inf, -math.inf
        while not self._stop.wait(max(0.0, next_tick - time.monotonic())):
            now = time.monotonic()
            next_tick += period
            if next_tick < now:  # fell a whole tick behind (a busy CPU): resync, no catch-up burst
                next_tick = now + period
            with self._lock:
                self._show(self._player.advance(min(now - last, 0.25)))
                pose = self._latest if self._pose_version != pushed_pose else None
                pushed_pose = self._pose_version
                traced, self._traced_due = self._traced_due, False
                trail = None
                if self._trail.version != pushed_trail and now - last_trail >= 1.0 / self.trail_hz:
                    trail = (self._trail.segments(), self._trail.colors())
                    pushed_trail, last_trail = self._trail.version, now
            last = now
            if pose is not None or trail is not None:
                self._push(pose, trail)
                with self._lock:
                    if traced:
                        self._traced_push_time = time.time()
                    self._pushes += 1
                    self._trail_pushes += trail is not None
                    self._push_times.append(now)
                    while self._push_times and self._push_times[0] < now - 2.0:
                        self._push_times.popleft()
            if self.follow and self._latest is not None and now - last_follow >= 1.0 / FOLLOW_HZ:
                last_follow = now
                self._follow(self._latest[:3])

    def _follow(self, target) -> None:
        """Carry every browser's camera along with the drone (``follow``), keeping its orbit."""
        server = self.server
        if server is None:
            return
        for client in list(server.get_clients().values()):
            cam = client.camera
            try:
                position, look_at = follow(cam.position, cam.look_at, target)
            except AssertionError:  # the browser has not reported its camera yet
                continue
            if np.allclose(look_at, cam.look_at, atol=1e-3):
                continue
            with client.atomic():
                cam.position = position  # moves the look-at point along (viser keeps the orientation)
                cam.look_at = look_at
            self.follow_moves += 1

    def _push(self, pose: Pose | None, trail: tuple[np.ndarray, np.ndarray] | None) -> None:
        """One tick's changes, as one atomic message burst."""
        server, drone, trail_node = self.server, self.drone_node, self.nodes["/trail"]
        if server is None:  # stop() gave up waiting for this thread
            return
        with server.atomic():
            if pose is not None:
                drone.position = pose[:3]
                drone.wxyz = pose[3:]
            if trail is not None:
                segments, colors = trail
                if len(segments):
                    trail_node.points = segments
                    trail_node.colors = colors
                trail_node.visible = len(segments) > 0

    # ---------------------------------------------------------------- scene
    def _build_scene(self) -> None:
        m, scene = self.model, self.server.scene
        data = mujoco.MjData(m)
        mujoco.mj_forward(m, data)
        for g in np.flatnonzero(m.geom_bodyid == 0):  # world geoms: the ground and any fixed ones
            self._add_geom(int(g), "")
        for b in range(1, m.nbody):
            if not any(_visible(m, g) for g in np.flatnonzero(m.geom_bodyid == b)):
                continue
            name = _body_node(m, b)
            self.nodes[name] = scene.add_frame(
                name, show_axes=False, position=_floats(data.xpos[b]), wxyz=_floats(data.xquat[b])
            )
            for g in np.flatnonzero(m.geom_bodyid == b):
                self._add_geom(int(g), name)
        self._add_cameras(self._drone)
        self.nodes["/trail"] = scene.add_line_segments(
            "/trail", np.zeros((1, 2, 3), np.float32), TRAIL_COLOR,
            thickness=3.0, thickness_units="screen", visible=False,
        )
        drone = _body_node(m, self._drone)
        if drone not in self.nodes:
            raise ValueError("the drone body has no visible geoms")
        self.drone_node = self.nodes[drone]
        self.server.initial_camera.position = CAMERA_POSITION
        self.server.initial_camera.look_at = CAMERA_LOOK_AT
        self.server.initial_camera.up = (0.0, 0.0, 1.0)
        # the trainer page has its own HUD: keep viser's panel out of the way (collapsed)
        self.server.gui.configure_theme(control_width="small", show_logo=False, show_share_button=False)
        box = self.server.gui.add_checkbox("follow the drone", initial_value=self.follow)
        box.on_update(lambda _: setattr(self, "follow", bool(box.value)))
        self.server.gui.main_panel.minimize()

    def _add_geom(self, g: int, parent: str) -> None:
        """One visual geom as a viser primitive, posed relative to its body's node."""
        m, scene = self.model, self.server.scene
        if not _visible(m, g):
            return
        name = f"{parent}/{m.geom(g).name or f'geom{g}'}"
        size, rgba = m.geom_size[g], m.geom_rgba[g]
        color = tuple(int(255 * c + 0.5) for c in rgba[:3])
        opacity = float(rgba[3]) if rgba[3] < 1.0 else None
        pose = {"position": _floats(m.geom_pos[g]), "wxyz": _floats(m.geom_quat[g])}
        kind = m.geom_type[g]
        if kind == mujoco.mjtGeom.mjGEOM_PLANE:
            w, h = (2 * float(size[0]), 2 * float(size[1])) if size[0] > 0 else (200.0, 200.0)  # 0: infinite
            node = scene.add_grid(
                name, w, h, cell_size=1.0, section_size=5.0, plane_color=color,
                plane_opacity=1.0, cell_color=(120, 140, 110), section_color=(90, 110, 80), **pose,
            )
        elif kind == mujoco.mjtGeom.mjGEOM_BOX:
            node = scene.add_box(name, color, _floats(2 * size), opacity=opacity, **pose)
        elif kind == mujoco.mjtGeom.mjGEOM_CYLINDER:  # viser's cylinder axis is local z, like MuJoCo's
            node = scene.add_cylinder(name, float(size[0]), float(2 * size[1]), color, opacity=opacity, **pose)
        elif kind == mujoco.mjtGeom.mjGEOM_SPHERE:
            node = scene.add_icosphere(name, float(size[0]), color, opacity=opacity, **pose)
        elif kind == mujoco.mjtGeom.mjGEOM_ELLIPSOID:
            node = scene.add_icosphere(name, 1.0, color, scale=_floats(size), opacity=opacity, **pose)
        elif kind == mujoco.mjtGeom.mjGEOM_CAPSULE:  # viser has no capsule: a cylinder with two caps
            r, half = float(size[0]), float(size[1])
            node = scene.add_cylinder(name, r, 2 * half, color, opacity=opacity, **pose)
            for i, z in enumerate((-half, half)):
                scene.add_icosphere(f"{name}/cap{i}", r, color, subdivisions=1, opacity=opacity,
                                    position=(0.0, 0.0, z))
        else:
            return  # meshes and height fields are not in our model
        self.nodes[name] = node

    def _add_cameras(self, body: int) -> None:
        """Mark the view of each camera on ``body`` (the downward camera) with a frustum."""
        m = self.model
        for c in np.flatnonzero(m.cam_bodyid == body):
            c = int(c)
            wide, high = (int(v) for v in m.cam_resolution[c])
            aspect = wide / high if wide > 1 and high > 1 else 4.0 / 3.0  # our camera is 320x240
            # MuJoCo cameras look along -z with y up; viser's frustum is OpenCV (+z forward, y
            # down): the same frame turned half a turn about its x axis.
            wxyz = np.zeros(4)
            mujoco.mju_mulQuat(wxyz, m.cam_quat[c], np.array([0.0, 1.0, 0.0, 0.0]))
            name = f"{_body_node(m, body)}/{m.cam(c).name or f'camera{c}'}"
            self.nodes[name] = self.server.scene.add_camera_frustum(
                name, fov=math.radians(float(m.cam_fovy[c])), aspect=aspect, scale=0.25,
                color=FRUSTUM_COLOR, thickness=0.01, position=_floats(m.cam_pos[c]), wxyz=_floats(wxyz),
            )


def _visible(m: mujoco.MjModel, g: int) -> bool:
    """Visual geoms only: the model's collision and mass geoms are transparent, in group 3."""
    return m.geom_rgba[g][3] > 0.0 and m.geom_group[g] < 3


def _floats(a) -> tuple[float, ...]:
    return tuple(float(v) for v in a)


def _body_node(m: mujoco.MjModel, b: int) -> str:
    return "/" + (m.body(b).name or f"body{b}")


def _drone_body_id(m: mujoco.MjModel, name: str | None) -> int:
    if name is not None:
        return m.body(name).id
    free = [int(m.jnt_bodyid[j]) for j in range(m.njnt) if m.jnt_type[j] == mujoco.mjtJoint.mjJNT_FREE]
    if len(free) != 1:
        raise ValueError(f"expected one free-joint body, found {len(free)}; pass drone_body")
    return free[0]
