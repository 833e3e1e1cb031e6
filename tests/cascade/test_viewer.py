"""The MeshCat chain viewer: poses from Pinocchio, bellows spans, recording, clean shutdown."""

from __future__ import annotations

import os

import numpy as np
import pytest

from pneutrunk.cascade.viewer import (
    STATUS_COLOURS,
    TRAIL_PIECE_FRAMES,
    ChainViewer,
    ViewerError,
    pressure_colour,
    span_transform,
)
from pneutrunk.modules.kinematics import ModuleGeometry
from pneutrunk.modules.physics.multibody import ChainModel
from pneutrunk.modules.profile.parameters import PNEUTRUNK


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    # A zombie is not a server; read its state.
    with open(f"/proc/{pid}/stat") as f:
        return f.read().split(")")[-1].split()[0] != "Z"


@pytest.fixture(scope="module")
def chain() -> ChainModel:
    return ChainModel([PNEUTRUNK] * 2, tool_offset_m=(0.0, 0.0, 0.05))


@pytest.fixture(scope="module")
def viewer(chain: ChainModel):
    v = ChainViewer(chain, record=True)
    yield v
    v.close()


@pytest.mark.parametrize("b", [(0.1, 0.2, 0.5), (0.0, 0.0, -1.0), (1.0, 0.0, 0.0)])
def test_span_transform_puts_cylinder_ends_on_the_points(b) -> None:
    a = np.array([0.05, -0.02, 0.1])
    t, length = span_transform(a, np.asarray(b))
    np.testing.assert_allclose(t[:3, :3] @ t[:3, :3].T, np.eye(3), atol=1e-12)
    assert np.linalg.det(t[:3, :3]) == pytest.approx(1.0)
    for sign, point in ((-1, a), (1, np.asarray(b))):
        np.testing.assert_allclose(t[:3, :3] @ [0, sign * length / 2, 0] + t[:3, 3], point,
                                   atol=1e-12)


def test_pressure_colour_runs_blue_to_red() -> None:
    low, high = pressure_colour(0.0, 5.0), pressure_colour(5.0, 5.0)
    assert low[2] > low[0] and high[0] > high[2]
    assert pressure_colour(9.0, 5.0) == high and pressure_colour(-1.0, 5.0) == low


def test_url_is_the_one_the_server_bound(viewer: ChainViewer) -> None:
    assert viewer.url.startswith("http://") and viewer.url.endswith("/static/")
    assert viewer.url == viewer.vis.window.web_url


def test_bellows_span_attachment_points(viewer: ChainViewer, chain: ChainModel) -> None:
    tilts = np.radians([[6.0, -4.0], [-3.0, 8.0]])
    poses, tip = viewer.scene_poses(tilts, np.full((2, 3), 2.0))
    by_path = {p.path: p for p in poses}
    geom = ModuleGeometry(PNEUTRUNK)
    # Module 1: its base is the world, so the bellows ends must be the IK geometry's points.
    b_in_base = geom.top_points_in_base(tilts[0, 0], tilts[0, 1])
    for i in range(3):
        p = by_path[f"chain/m1/bellows{i + 1}"]
        r, o = p.transform[:3, :3], p.transform[:3, 3]
        np.testing.assert_allclose(r @ [0, -p.length_m / 2, 0] + o, geom.base_points_m[i],
                                   atol=1e-9)
        np.testing.assert_allclose(r @ [0, p.length_m / 2, 0] + o, b_in_base[i], atol=1e-9)
        assert p.length_m == pytest.approx(geom.bellows_lengths(*tilts[0])[i])
    # Module 2 hangs on module 1's top plate; the tip is Pinocchio's.
    top_poses = chain.top_poses(tilts)
    np.testing.assert_allclose(by_path["chain/m2/plate"].transform, top_poses[1].homogeneous)
    np.testing.assert_allclose(tip, chain.tip_pose(tilts).translation)


def test_record_saves_a_standalone_animation(viewer: ChainViewer, tmp_path) -> None:
    for k in range(5):
        viewer.update(np.radians(np.full((2, 2), 2.0 * k)), np.full((2, 3), k))
    path = viewer.save_html(tmp_path / "rec.html")
    html = path.read_text()
    assert "MeshCat.Viewer" in html and "fetch(\"data:" in html
    assert viewer.frames_recorded >= 5


def test_save_html_needs_record(chain: ChainModel, tmp_path) -> None:
    with ChainViewer(chain) as v, pytest.raises(ViewerError):
        v.save_html(tmp_path / "x.html")


def test_close_leaves_no_server(chain: ChainModel) -> None:
    v = ChainViewer(chain)
    pid = v.server_pid
    assert pid is not None and _alive(pid)
    v.close()
    assert not _alive(pid)
    v.close()  # idempotent


def test_second_viewer_reports_the_port_it_actually_bound(chain: ChainModel,
                                                          viewer: ChainViewer) -> None:
    import urllib.request

    with ChainViewer(chain) as second:
        assert second.url != viewer.url  # the first one holds its port
        for url in (viewer.url, second.url):
            with urllib.request.urlopen(url, timeout=10) as page:
                assert page.status == 200 and b"meshcat" in page.read().lower()


def scene_commands(viewer: ChainViewer) -> list[dict]:
    """The commands the server replays to a new page (and writes into static HTML), in order."""
    import base64
    import re

    import umsgpack

    html = viewer.vis.static_html()
    blobs = re.findall(r'fetch\("data:application/octet-binary;base64,([^"]+)"\)', html)
    return [umsgpack.unpackb(base64.b64decode(b)) for b in blobs]


def _texts(commands: list[dict]) -> dict[str, str]:
    """Path -> text of every object drawn with meshcat's text texture."""
    out = {}
    for c in commands:
        if c["type"] == "set_object":
            for texture in c["object"].get("textures", []):
                if texture.get("type") == "_text":
                    out[c["path"]] = texture["text"]
    return out


def test_scene_has_a_legend_numbers_a_status_label_and_a_coloured_goal(chain) -> None:
    with ChainViewer(chain) as v:
        v.set_goal(chain.tip_pose(np.zeros((2, 2))), label="home", status="moving")
        v.set_goal(chain.tip_pose(np.zeros((2, 2))), label="home", status="unreachable")
        commands = scene_commands(v)
    texts = _texts(commands)
    assert texts["/meshcat/chain/m1/plate/number"] == "1"
    assert texts["/meshcat/chain/m2/plate/number"] == "2"
    assert texts["/meshcat/labels/n0"] == "home: moving"
    assert texts["/meshcat/labels/n1"] == "home: unreachable"
    props = [(c["path"], c["property"], c["value"]) for c in commands
             if c["type"] == "set_property"]
    assert ("/meshcat/labels/n0", "visible", False) in props       # replaced by n1
    colour = [v for p, k, v in props if p == "/meshcat/goal/ball" and k == "color"][-1]
    want = [((STATUS_COLOURS["unreachable"] >> s) & 0xFF) / 255 for s in (16, 8, 0)]
    np.testing.assert_allclose(colour[:3], want)
    legend = next(c for c in commands if c["type"] == "set_object"
                  and c["path"] == "/meshcat/legend")
    assert legend["object"]["images"][0]["url"].startswith("data:image/png;base64,")


def test_camera_frames_the_chain_and_the_grid_is_under_the_base(chain) -> None:
    with ChainViewer(chain) as v:
        commands = scene_commands(v)
        height = v.chain_height_m
    transforms = {c["path"]: np.array(c["matrix"]).reshape(4, 4).T for c in commands
                  if c["type"] == "set_transform"}
    # The scene is lowered by half the chain's height: the camera looks at its middle.
    assert transforms["/meshcat"][2, 3] == pytest.approx(-0.5 * height)
    grid_z = transforms["/Grid"][2, 3] - transforms["/meshcat"][2, 3]
    assert grid_z == pytest.approx(-PNEUTRUNK.plate_thickness_m)   # under the base plate
    camera = next(c["value"] for c in commands if c["type"] == "set_property"
                  and c["path"] == "/Cameras/default/rotated/<object>")
    assert 0.8 * height < np.linalg.norm(camera) < 3.0 * height


def test_recording_binds_colours_to_meshes_and_is_replayed_last(chain, tmp_path) -> None:
    with ChainViewer(chain, record=True) as v:
        for k in range(3 * TRAIL_PIECE_FRAMES + 1):
            v.update(np.radians(np.full((2, 2), 0.5 * k)), np.full((2, 3), 0.3 * k))
        v.save_html(tmp_path / "rec.html")
        commands = scene_commands(v)
        pieces = v.trail_pieces
    assert commands[-1]["type"] == "set_animation"  # after every object it animates
    tracks = {(a["path"], t["name"]) for a in commands[-1]["animations"]
              for t in a["clip"]["tracks"]}
    colour_paths = {p for p, name in tracks if name == ".material.color"}
    assert colour_paths == {f"/meshcat/chain/m{k}/bellows{i}/<object>"
                            for k in (1, 2) for i in (1, 2, 3)}
    # The trail grows: a piece every TRAIL_PIECE_FRAMES frames, each hidden until its frame.
    assert pieces == 3
    for j in range(pieces):
        keys = next(t["keys"] for a in commands[-1]["animations"] for t in a["clip"]["tracks"]
                    if a["path"] == f"/meshcat/trail/p{j}" and t["name"] == ".visible")
        assert [k["value"] for k in keys] == [False, True]
        assert keys[1]["time"] == 1 + TRAIL_PIECE_FRAMES * (j + 1)  # frame 0: the start
