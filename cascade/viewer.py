"""MeshCat view of a chain: plates, joints, bellows coloured by pressure, goal, status, trail.

Poses come from Pinocchio's frame placements (``framesForwardKinematics``): the plates at
``m{k}_top``, the universal joints at the joints ``m{k}_ry``, the tool at ``tip``. A bellows
is a unit cylinder scaled and turned to span its attachment points ``a_i`` (on the plate
below, ``m{k-1}_top`` or the world) and ``b_i`` (on ``m{k}_top``); its colour runs from blue
(0 bar) to red (the regulator's limit), as the legend beside the chain shows. The goal is a
triad with a ball coloured by the goal's status (:data:`STATUS_COLOURS`), and a text label
names the goal and its status; every module carries its number.

meshcat-python runs its web server as a child process and picks the next free port when
one is busy, so the URL to open is the one the server reports (:attr:`ChainViewer.url`).
:meth:`ChainViewer.close` ends that process (also registered with ``atexit``, and used by
the context manager), so no server is left behind.

With ``record=True`` every :meth:`ChainViewer.update` also becomes a keyframe of a meshcat
animation; :meth:`ChainViewer.save_html` writes it as one static HTML file that plays back in
any browser, without a server. The recording animates what the live view shows: poses, each
bellows' colour (a ``material.color`` track on the mesh, ``<object>``, below the bellows'
node: the node itself is a ``THREE.Group`` without a material, which is what made three.js
log ``PropertyBinding: Can not bind to objectName of node undefined``), the trail (drawn in
pieces that appear in turn), the goal marker and each goal's label (shown in turn).
"""

from __future__ import annotations

import atexit
import contextlib
import io
import math
import subprocess
from dataclasses import dataclass
from pathlib import Path

import meshcat.geometry as g
import meshcat.transformations as tf
import numpy as np
import pinocchio as pin
from meshcat.commands import SetAnimation

from pneutrunk.cascade.errors import CascadeError
from pneutrunk.modules.kinematics import ModuleGeometry
from pneutrunk.modules.physics.multibody import TIP_FRAME, ChainModel

BELLOWS_RADIUS_M = 0.028
JOINT_RADIUS_M = 0.018
TRAIL_DECIMATION = 1
#: In a recording the trail is drawn in pieces of this many frames, each shown from its end.
TRAIL_PIECE_FRAMES = 5
#: Colour of the goal marker by the goal's status (``moving``: the closed loop is on it).
STATUS_COLOURS: dict[str, int] = {
    "moving": 0x3080e0,
    "reached": 0x20b040,
    "clamped": 0xe0a020,
    "overloaded": 0xe06010,
    "unreachable": 0xd02020,
    "missed": 0xe05090,
}
#: Scene path the recorded animation is filed under (see :class:`_SetAnimationLast`).
ANIMATION_PATH = "/zz_recorded_animation"
#: Pressure range of the colour legend [bar] (the regulators' working range).
LEGEND_RANGE_BAR = (0.0, 5.0)
#: The camera looks from this azimuth [deg] (from +x towards +y) and elevation [deg].
CAMERA_AZIMUTH_DEG = -20.0
CAMERA_ELEVATION_DEG = 20.0
_CAMERA_FOV_DEG = 75.0  # meshcat's default perspective camera
# meshcat's scene is y-up: a z-up world point (x, y, z) is (x, z, -y) below the camera node.
_R_CYL_Z = np.array([[1.0, 0.0, 0.0, 0.0], [0.0, 0.0, -1.0, 0.0],
                     [0.0, 1.0, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0]])  # meshcat y axis -> z


class _SetAnimationLast(SetAnimation):
    """meshcat's ``set_animation`` command, filed under a scene path of its own.

    The server replays its scene tree depth first, each node before its children, and
    files ``Visualizer.set_animation`` at the root: so a page opened later (and
    ``static_html``) binds the animation before the meshes exist, to placeholder groups
    without a material. Filed under a root child made last, it is replayed last.
    """

    def lower(self) -> dict:
        """The command, with its path."""
        return {**super().lower(), "path": ANIMATION_PATH}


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


class PlaneGeometry(g.Geometry):
    """three.js ``PlaneGeometry``: a rectangle in its local x-y plane, facing +z.

    meshcat-python 0.3 has no class for it; text and images are drawn on it.

    Args:
        width_m: Size along x [m].
        height_m: Size along y [m].
    """

    def __init__(self, width_m: float, height_m: float) -> None:
        super().__init__()
        self.width_m = float(width_m)
        self.height_m = float(height_m)

    def lower(self, object_data: dict) -> dict:
        """The three.js JSON of the geometry."""
        return {"uuid": self.uuid, "type": "PlaneGeometry", "width": self.width_m,
                "height": self.height_m}


def text_material(text: str, font_size_px: int = 48) -> g.MeshBasicMaterial:
    """A material showing ``text`` (meshcat's ``_text`` canvas texture, black, centred)."""
    texture = g.GenericTexture({"type": "_text", "text": text, "font_size": font_size_px,
                                "font_face": "sans-serif"})
    return g.MeshBasicMaterial(map=texture, transparent=True)


def pressure_colour(pressure_bar: float, limit_bar: float) -> tuple[float, float, float]:
    """RGB in ``[0, 1]``: blue at 0 bar, through violet, to red at ``limit_bar``."""
    s = float(np.clip(pressure_bar / limit_bar, 0.0, 1.0))
    return (0.15 + 0.8 * s, 0.25 * (1.0 - s), 0.9 * (1.0 - s) + 0.1)


def _rgb_int(rgb: tuple[float, float, float]) -> int:
    r, g_, b = (int(round(255 * c)) for c in rgb)
    return (r << 16) | (g_ << 8) | b


def _rgb(colour: int) -> list[float]:
    return [((colour >> shift) & 0xFF) / 255.0 for shift in (16, 8, 0)]


def legend_png(range_bar: tuple[float, float] = LEGEND_RANGE_BAR) -> bytes:
    """A PNG colour bar of :func:`pressure_colour` over ``range_bar`` [bar], with ticks."""
    from matplotlib.colors import ListedColormap, Normalize
    from matplotlib.figure import Figure

    low, high = range_bar
    colours = [pressure_colour(p, high) for p in np.linspace(low, high, 256)]
    fig = Figure(figsize=(1.3, 3.2), dpi=100)
    ax = fig.add_axes((0.15, 0.05, 0.25, 0.82))
    fig.colorbar(_scalar_mappable(ListedColormap(colours), Normalize(low, high)), cax=ax,
                 ticks=np.arange(low, high + 0.5, 1.0))
    ax.tick_params(labelsize=11)
    fig.text(0.05, 0.92, "bellows [bar]", fontsize=10)
    out = io.BytesIO()
    fig.savefig(out, format="png", transparent=False, facecolor="white")
    return out.getvalue()


def _scalar_mappable(cmap, norm):  # noqa: ANN001, ANN202 - matplotlib types
    from matplotlib.cm import ScalarMappable

    return ScalarMappable(norm=norm, cmap=cmap)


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


def facing_camera(position_m: np.ndarray | tuple[float, float, float]) -> np.ndarray:
    """Pose of an upright plane at ``position_m`` [m] whose front faces the camera."""
    azimuth = math.radians(CAMERA_AZIMUTH_DEG)
    # Plane normal (local z) towards the camera, local y up (world z).
    normal = np.array([math.cos(azimuth), math.sin(azimuth), 0.0])
    up = np.array([0.0, 0.0, 1.0])
    t = np.eye(4)
    t[:3, 0], t[:3, 1], t[:3, 2] = np.cross(up, normal), up, normal
    t[:3, 3] = position_m
    return t


class ChainViewer:
    """Live (and optionally recorded) MeshCat view of a chain.

    Args:
        chain: The chain model.
        record: Keep every update as an animation keyframe for :meth:`save_html`.
        trail_length: Tip positions kept in the live trail (a recording keeps all).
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
        self._trail_pieces = 0
        self._updates = 0
        self.record = record
        self.frame_rate_hz = float(frame_rate_hz)
        self._frame = 0
        self._animation = None
        self._labels = 0
        self._goal_shown = False
        self._pressures: list[np.ndarray] = []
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
    @property
    def chain_height_m(self) -> float:
        """Height of the chain at zero tilt, base plate to the last top plate [m]."""
        return float(sum(p.joint_height_m + p.top_offset_m + p.plate_thickness_m
                         for p in self.chain.profiles))

    def _build_scene(self) -> None:
        vis = self.vis
        for node in ("chain", "goal", "labels", "trail", "legend"):
            vis[node].delete()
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
            number = vis[f"chain/m{k}/plate/number"]
            number.set_object(g.Mesh(PlaneGeometry(0.07, 0.07), text_material(str(k), 160)))
            number.set_transform(facing_camera(
                self._beside_chain(profile.plate_radius_m + 0.05, 0.01)))
            vis[f"chain/m{k}/joint"].set_object(g.Sphere(JOINT_RADIUS_M), gold)
            for i in range(3):
                vis[f"chain/m{k}/bellows{i + 1}"].set_object(
                    g.Cylinder(1.0, BELLOWS_RADIUS_M),
                    g.MeshLambertMaterial(color=_rgb_int(pressure_colour(0.0, 1.0)),
                                          opacity=0.85, transparent=True))
        height = self.chain_height_m
        legend_height_m = max(0.15, 0.5 * height)
        vis["legend"].set_object(
            g.Mesh(PlaneGeometry(legend_height_m * 1.3 / 3.2, legend_height_m),
                   g.MeshBasicMaterial(map=g.ImageTexture(image=g.PngImage(legend_png())))))
        vis["legend"].set_transform(facing_camera(
            self._beside_chain(-(base.plate_radius_m + 0.12), 0.5 * legend_height_m)))
        self._frame_camera(height)
        self.update(np.zeros((self.chain.module_count, 2)),
                    np.zeros((self.chain.module_count, 3)))
        self._trail.clear()
        vis["goal"].set_property("visible", False)
        if self._animation is not None:
            with self._animation.at_frame(self.vis, 0) as frame:
                frame["goal"].set_property("visible", "boolean", False)

    def _beside_chain(self, offset_m: float, z_m: float) -> np.ndarray:
        """A point ``offset_m`` [m] right of the chain axis (seen from the camera), at ``z_m``."""
        azimuth = math.radians(CAMERA_AZIMUTH_DEG)
        right = np.array([-math.sin(azimuth), math.cos(azimuth), 0.0])
        return offset_m * right + np.array([0.0, 0.0, z_m])

    def _frame_camera(self, height_m: float) -> None:
        """Look at the chain's middle from where the whole chain fills most of the view."""
        # meshcat's camera looks at the world origin (three.js lookAt takes a world point),
        # so the scene is lowered by half the chain's height instead.
        self.vis.set_transform(tf.translation_matrix([0.0, 0.0, -0.5 * height_m]))
        base_m = [0.0, 0.0, -0.5 * height_m - self.chain.profiles[0].plate_thickness_m]
        self.vis["/Grid"].set_transform(tf.translation_matrix(base_m))  # under the base
        self.vis["/Axes"].set_transform(tf.translation_matrix(base_m))
        visible = 1.5 * height_m + 0.3         # chain, the label above it, the floor below
        distance = visible / (2.0 * math.tan(math.radians(_CAMERA_FOV_DEG / 2)))
        az, el = math.radians(CAMERA_AZIMUTH_DEG), math.radians(CAMERA_ELEVATION_DEG)
        x, y, z = (distance * math.cos(el) * math.cos(az), distance * math.cos(el) * math.sin(az),
                   distance * math.sin(el))
        self.vis["/Cameras/default/rotated/<object>"].set_property("position", [x, z, -y])

    def set_goal(self, pose: pin.SE3 | None, label: str | None = None,
                 status: str | None = None) -> None:
        """Show the goal as a triad and a ball coloured by ``status``, with a text label.

        Called again for the same goal with its final status (e.g. ``missed``), it recolours
        the marker and relabels it. ``None`` hides the goal and its label.

        Args:
            pose: The goal pose (``None``: hide it).
            label: Name of the goal for the label.
            status: A key of :data:`STATUS_COLOURS` (``None``: ``moving``).
        """
        self._hide_label()
        if pose is None:
            self.vis["goal"].set_property("visible", False)
            self._keyframe_visible("goal", False)
            return
        status = status or "moving"
        colour = STATUS_COLOURS.get(status, STATUS_COLOURS["moving"])
        if not self._goal_shown:
            self.vis["goal/triad"].set_object(g.triad(0.08))
            self.vis["goal/ball"].set_object(g.Sphere(0.02),
                                             g.MeshLambertMaterial(color=colour))
            self._goal_shown = True
        self.vis["goal"].set_property("visible", True)
        self.vis["goal"].set_transform(pose.homogeneous)
        self.vis["goal/ball"].set_property("color", [*_rgb(colour), 1.0])
        text = f"{label}: {status}" if label else status
        path = f"labels/n{self._labels}"
        self._labels += 1
        self.vis[path].set_object(g.Mesh(PlaneGeometry(0.3, 0.3), text_material(text, 40)))
        self.vis[path].set_transform(facing_camera((0.0, 0.0, self.chain_height_m + 0.07)))
        if self._animation is not None:
            with self._animation.at_frame(self.vis, self._frame) as frame:
                frame["goal"].set_transform(pose.homogeneous)
                frame["goal"].set_property("visible", "boolean", True)
                frame["goal/ball/<object>"].set_property("material.color", "color",
                                                         _rgb(colour))
            self._keyframe_appears(path)

    def _hide_label(self) -> None:
        if self._labels:
            path = f"labels/n{self._labels - 1}"
            self.vis[path].set_property("visible", False)
            self._keyframe_visible(path, False)

    def _keyframe_visible(self, path: str, visible: bool) -> None:
        if self._animation is not None:
            with self._animation.at_frame(self.vis, self._frame) as frame:
                frame[path].set_property("visible", "boolean", visible)

    def _keyframe_appears(self, path: str) -> None:
        """In the recording, ``path`` is hidden until the current frame."""
        if self._frame > 0:
            with self._animation.at_frame(self.vis, 0) as frame:
                frame[path].set_property("visible", "boolean", False)
        self._keyframe_visible(path, True)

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
        if self._animation is not None:
            with self._animation.at_frame(self.vis, self._frame) as frame:
                for pose in poses:
                    frame[pose.path].set_transform(pose.transform)
                    if pose.length_m is not None:
                        frame[pose.path].set_property("scale", "vector3",
                                                      [1.0, pose.length_m, 1.0])
                        # The material belongs to the mesh below the node.
                        frame[f"{pose.path}/<object>"].set_property(
                            "material.color", "color", list(pose.colour))
            self._pressures.append(np.array(pressures_bar, dtype=float))
        self._update_trail(tip)
        if self._animation is not None:
            self._frame += 1
        self._updates += 1

    def _update_trail(self, tip: np.ndarray) -> None:
        self._trail.append(tip)
        if self._animation is not None:
            self._record_trail()
            return
        del self._trail[:-self.trail_length]
        if len(self._trail) < 2 or self._updates % TRAIL_DECIMATION:
            return
        points = np.array(self._trail, dtype=np.float32).T
        self.vis["trail"].set_object(g.Line(g.PointsGeometry(points),
                                            g.LineBasicMaterial(color=0x20a040)))

    def _record_trail(self) -> None:
        """A piece of trail every :data:`TRAIL_PIECE_FRAMES` frames, shown from then on."""
        if len(self._trail) <= TRAIL_PIECE_FRAMES:
            return
        points = np.array(self._trail, dtype=np.float32).T
        path = f"trail/p{self._trail_pieces}"
        self._trail_pieces += 1
        self.vis[path].set_object(g.Line(g.PointsGeometry(points),
                                         g.LineBasicMaterial(color=0x20a040)))
        self._keyframe_appears(path)
        del self._trail[:-1]  # the next piece starts where this one ends

    # -- output ---------------------------------------------------------------------------------
    @property
    def frames_recorded(self) -> int:
        """Keyframes in the recorded animation."""
        return self._frame

    @property
    def trail_pieces(self) -> int:
        """Pieces of trail in the recording (one per :data:`TRAIL_PIECE_FRAMES` frames)."""
        return self._trail_pieces

    @property
    def recorded_pressures_bar(self) -> np.ndarray:
        """The bellows pressures of every recorded frame, ``(frames, N, 3)`` [bar]."""
        return np.array(self._pressures).reshape(-1, self.chain.module_count, 3)

    def save_html(self, path: str | Path) -> Path:
        """Write the scene, with the recorded animation, as one static HTML file.

        Raises:
            ViewerError: If the viewer was not created with ``record=True``.
        """
        if self._animation is None:
            raise ViewerError("save_html needs a viewer created with record=True")
        self.vis.window.send(_SetAnimationLast(self._animation, play=True, repetitions=1))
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
