"""MeshCat view of a chain: plates, joints, bellows coloured by pressure, goal triad, tip trail.

Poses come from Pinocchio's frame placements (``framesForwardKinematics``): the plates at
``m{k}_top``, the universal joints at the joints ``m{k}_ry``, the tool at ``tip``. A bellows
is a unit cylinder scaled and turned to span its attachment points ``a_i`` (on the plate
below, ``m{k-1}_top`` or the world) and ``b_i`` (on ``m{k}_top``); its colour runs from blue
(0 bar) to red (the regulator's limit).

meshcat-python runs its web server as a child process and picks the next free port when
one is busy, so the URL to open is the one the server reports (:attr:`ChainViewer.url`).
:meth:`ChainViewer.close` ends that process (also registered with ``atexit``, and used by
the context manager), so no server is left behind.

With ``record=True`` every :meth:`ChainViewer.update` also becomes a keyframe of a meshcat
animation; :meth:`ChainViewer.save_html` writes it as one static HTML file that plays back in
any browser, without a server.
"""

from __future__ import annotations

import atexit
import contextlib
import io
import subprocess
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pinocchio as pin

from pneutrunk.cascade.errors import CascadeError
from pneutrunk.modules.kinematics import ModuleGeometry
from pneutrunk.modules.physics.multibody import TIP_FRAME, ChainModel

BELLOWS_RADIUS_M = 0.028
JOINT_RADIUS_M = 0.018
TRAIL_DECIMATION = 1


@dataclass(frozen=True)
class ScenePose:
    """Pose of one scene node.

    Attributes:
        path: MeshCat path.
        transform: 4x4 pose in the world frame (no scale).
        length_m: For a bellows, its length between the attachment points [m].
        colour: For a bellows, RGB in ``[0, 1]`` from its pressure.
    """

    path: str
    transform: np.ndarray
    length_m: float | None = None
    colour: tuple[float, float, float] | None = None


class ViewerError(CascadeError):
    """The MeshCat viewer could not be started or used."""


def pressure_colour(pressure_bar: float, limit_bar: float) -> tuple[float, float, float]:
    """RGB in ``[0, 1]``: blue at 0 bar, through violet, to red at ``limit_bar``."""
    s = float(np.clip(pressure_bar / limit_bar, 0.0, 1.0))
    return (0.15 + 0.8 * s, 0.25 * (1.0 - s), 0.9 * (1.0 - s) + 0.1)


def _rgb_int(rgb: tuple[float, float, float]) -> int:
    r, g, b = (int(round(255 * c)) for c in rgb)
    return (r << 16) | (g << 8) | b


def span_transform(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, float]:
    """Pose of a cylinder (meshcat's axis is y) whose axis runs from ``a`` to ``b`` [m].

    Returns:
        ``(T, length)``: the 4x4 pose of the cylinder centre and the distance [m].
    """
    d = np.asarray(b, dtype=float) - np.asarray(a, dtype=float)
    length = float(np.linalg.norm(d))
    y = d / length if length > 0 else np.array([0.0, 0.0, 1.0])
    helper = np.array([1.0, 0.0, 0.0]) if abs(y[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    x = np.cross(y, helper)
    x /= np.linalg.norm(x)
    z = np.cross(x, y)
    t = np.eye(4)
    t[:3, 0], t[:3, 1], t[:3, 2] = x, y, z
    t[:3, 3] = 0.5 * (np.asarray(a, dtype=float) + np.asarray(b, dtype=float))
    return t, length


_R_CYL_Z = np.array([[1.0, 0.0, 0.0, 0.0], [0.0, 0.0, -1.0, 0.0],
                     [0.0, 1.0, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0]])  # meshcat y axis -> z


class ChainViewer:
    """Live (and optionally recorded) MeshCat view of a chain.

    Args:
        chain: The chain model.
        record: Keep every update as an animation keyframe for :meth:`save_html`.
        trail_length: Tip positions kept in the trail.
        frame_rate_hz: Updates per second of chain time the viewer wants, and the frame
            rate of the recorded animation [Hz].
        zmq_url: Connect to an already running meshcat server instead of starting one.

    Raises:
        ViewerError: If the meshcat server cannot be started.
    """

    def __init__(self, chain: ChainModel, record: bool = False, trail_length: int = 500,
                 frame_rate_hz: float = 15.0, zmq_url: str | None = None) -> None:
        import meshcat

        self.chain = chain
        self.model = chain.model
        self.data = chain.model.createData()
        self.geometries = tuple(ModuleGeometry(p) for p in chain.profiles)
        self._joint_ids = tuple(self.model.getJointId(f"m{k + 1}_ry")
                                for k in range(chain.module_count))
        self.trail_length = int(trail_length)
        self._trail: list[np.ndarray] = []
        self._updates = 0
        self.record = record
        self.frame_rate_hz = float(frame_rate_hz)
        self._frame = 0
        self._animation = None
        self._server: subprocess.Popen | None = None
        out = io.StringIO()
        try:
            with contextlib.redirect_stdout(out):  # meshcat prints its URL itself
                self.vis = meshcat.Visualizer(zmq_url=zmq_url)
        except Exception as exc:  # noqa: BLE001 - any failure of the third-party server
            raise ViewerError(f"cannot start the meshcat server: {exc}") from exc
        self._server = getattr(self.vis.window, "server_proc", None)
        atexit.register(self.close)
        self.url = self.vis.url()
        if record:
            from meshcat.animation import Animation

            self._animation = Animation(default_framerate=int(round(frame_rate_hz)))
        self._build_scene()

    # -- scene ----------------------------------------------------------------------------------
    def _build_scene(self) -> None:
        import meshcat.geometry as g
        import meshcat.transformations as tf

        vis = self.vis
        vis["chain"].delete()
        grey = g.MeshLambertMaterial(color=0x9a9aa5)
        gold = g.MeshLambertMaterial(color=0xe0b020)
        base = self.chain.profiles[0]
        vis["chain/base_plate"].set_object(
            g.Cylinder(base.plate_thickness_m, base.plate_radius_m), grey)
        vis["chain/base_plate"].set_transform(
            tf.translation_matrix([0, 0, -base.plate_thickness_m / 2]) @ _R_CYL_Z)
        for k, profile in enumerate(self.chain.profiles, start=1):
            vis[f"chain/m{k}/plate/geom"].set_object(
                g.Cylinder(profile.plate_thickness_m, profile.plate_radius_m), grey)
            vis[f"chain/m{k}/plate/geom"].set_transform(
                tf.translation_matrix([0, 0, profile.plate_thickness_m / 2]) @ _R_CYL_Z)
            vis[f"chain/m{k}/joint"].set_object(g.Sphere(JOINT_RADIUS_M), gold)
            for i in range(3):
                vis[f"chain/m{k}/bellows{i + 1}"].set_object(
                    g.Cylinder(1.0, BELLOWS_RADIUS_M),
                    g.MeshLambertMaterial(color=_rgb_int(pressure_colour(0.0, 1.0)),
                                          opacity=0.85, transparent=True))
        height = sum(p.joint_height_m + p.top_offset_m + p.plate_thickness_m
                     for p in self.chain.profiles)
        # The orbit target stays at the world origin; the camera position is in meshcat's
        # y-up "rotated" frame: (x, height, -y).
        vis["/Cameras/default/rotated/<object>"].set_property(
            "position", [1.6 * height + 0.3, 0.9 * height + 0.1, 0.5 * height + 0.1])
        self.update(np.zeros((self.chain.module_count, 2)),
                    np.zeros((self.chain.module_count, 3)))
        self._trail.clear()

    def set_goal(self, pose: pin.SE3 | None) -> None:
        """Show the goal as a triad with a small sphere (``None`` hides it)."""
        import meshcat.geometry as g

        if pose is None:
            self.vis["goal"].delete()
            return
        self.vis["goal/triad"].set_object(g.triad(0.08))
        self.vis["goal/ball"].set_object(g.Sphere(0.012),
                                         g.MeshLambertMaterial(color=0x20c040))
        self.vis["goal"].set_transform(pose.homogeneous)
        if self._animation is not None:
            with self._animation.at_frame(self.vis, self._frame) as frame:
                frame["goal"].set_transform(pose.homogeneous)

    def scene_poses(self, tilts_rad: np.ndarray, pressures_bar: np.ndarray
                    ) -> tuple[list[ScenePose], np.ndarray]:
        """Poses of every moving scene node at the given state (Pinocchio placements).

        Args:
            tilts_rad: ``(N, 2)`` tilts [rad].
            pressures_bar: ``(N, 3)`` bellows pressures [bar].

        Returns:
            The node poses and the tip position [m].
        """
        model, data = self.model, self.data
        q = self.chain.tilts_to_q(np.asarray(tilts_rad, dtype=float))
        pin.framesForwardKinematics(model, data, q)
        poses: list[ScenePose] = []
        below = np.eye(4)
        pressures = np.asarray(pressures_bar, dtype=float)
        for k, geom in enumerate(self.geometries):
            top = data.oMf[self.chain.top_frame_ids[k]].homogeneous
            poses.append(ScenePose(f"chain/m{k + 1}/plate", top))
            joint = data.oMi[self._joint_ids[k]].homogeneous
            poses.append(ScenePose(f"chain/m{k + 1}/joint", joint))
            a = below[:3, :3] @ geom.base_points_m.T + below[:3, 3:4]
            b = top[:3, :3] @ geom.top_points_m.T + top[:3, 3:4]
            limit = geom.profile.pressure_max_bar
            for i in range(3):
                t, length = span_transform(a[:, i], b[:, i])
                poses.append(ScenePose(f"chain/m{k + 1}/bellows{i + 1}", t, length,
                                       pressure_colour(pressures[k, i], limit)))
            below = top
        tip = data.oMf[self.model.getFrameId(TIP_FRAME)].translation.copy()
        return poses, tip

    def update(self, tilts_rad: np.ndarray, pressures_bar: np.ndarray) -> None:
        """Move the chain to ``tilts_rad`` ``(N, 2)``; colour by ``pressures_bar`` ``(N, 3)``."""
        poses, tip = self.scene_poses(tilts_rad, pressures_bar)
        for pose in poses:
            node = self.vis[pose.path]
            if pose.length_m is None:
                node.set_transform(pose.transform)
            else:
                node.set_transform(pose.transform @ np.diag([1.0, pose.length_m, 1.0, 1.0]))
                node.set_property("color", [*pose.colour, 0.85])
        self._update_trail(tip)
        if self._animation is not None:
            with self._animation.at_frame(self.vis, self._frame) as frame:
                for pose in poses:
                    frame[pose.path].set_transform(pose.transform)
                    if pose.length_m is not None:
                        frame[pose.path].set_property("scale", "vector3",
                                                      [1.0, pose.length_m, 1.0])
                        frame[pose.path].set_property("material.color", "color",
                                                      list(pose.colour))
            self._frame += 1
        self._updates += 1

    def _update_trail(self, tip: np.ndarray) -> None:
        import meshcat.geometry as g

        self._trail.append(tip)
        del self._trail[:-self.trail_length]
        if len(self._trail) < 2 or self._updates % TRAIL_DECIMATION:
            return
        points = np.array(self._trail, dtype=np.float32).T
        self.vis["trail"].set_object(g.Line(g.PointsGeometry(points),
                                            g.LineBasicMaterial(color=0x20a040)))

    # -- output ---------------------------------------------------------------------------------
    @property
    def frames_recorded(self) -> int:
        """Keyframes in the recorded animation."""
        return self._frame

    def save_html(self, path: str | Path) -> Path:
        """Write the scene, with the recorded animation, as one static HTML file.

        Raises:
            ViewerError: If the viewer was not created with ``record=True``.
        """
        if self._animation is None:
            raise ViewerError("save_html needs a viewer created with record=True")
        self.vis.set_animation(self._animation, play=True, repetitions=1)
        path = Path(path)
        path.write_text(self.vis.static_html(), encoding="utf-8")
        return path

    def close(self) -> None:
        """Stop the meshcat server this viewer started (idempotent)."""
        server, self._server = self._server, None
        if server is None:
            return
        with contextlib.suppress(Exception):
            self.vis.window.zmq_socket.close(linger=0)
        if server.poll() is None:
            server.terminate()
            try:
                server.wait(timeout=3.0)
            except subprocess.TimeoutExpired:
                server.kill()
                server.wait()
        for stream in (server.stdout, server.stderr):
            if stream is not None:
                with contextlib.suppress(Exception):
                    stream.close()
        with contextlib.suppress(Exception):
            atexit.unregister(self.close)

    @property
    def server_pid(self) -> int | None:
        """Process id of the meshcat server this viewer started (``None`` once closed)."""
        return None if self._server is None else self._server.pid

    def __enter__(self) -> ChainViewer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
