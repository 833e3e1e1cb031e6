"""Chain build: URDF, Pinocchio model, feed-forward models, calibrated tilt ranges."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from pneutrunk.cascade.config import default_config, parse_config
from pneutrunk.cascade.model import FrameNotFoundError, build_chain, config_urdf
from pneutrunk.modules.calibration.feedforward import default_model_path, load_default_model
from pneutrunk.modules.profile.parameters import get_profile

REPO = Path(__file__).resolve().parents[2]


def test_checked_in_urdf_is_what_the_default_config_generates():
    assert (REPO / "urdf" / "pneutrunk_3.urdf").read_text() == config_urdf(default_config())


def test_model_is_built_from_the_urdf_text(default_chain):
    rebuilt = pin.buildModelFromXML(default_chain.urdf)
    assert rebuilt.nq == default_chain.model.model.nq == 6
    assert [f.name for f in rebuilt.frames] == list(default_chain.frame_names)


@pytest.mark.parametrize("name", ["base", "m1_top", "m2_top", "m3_top", "tip"])
def test_frames_by_name(default_chain, name):
    fid = default_chain.frame_id(name)
    assert default_chain.model.model.frames[fid].name == name


def test_unknown_frame_lists_the_valid_ones(default_chain):
    with pytest.raises(FrameNotFoundError) as info:
        default_chain.frame_id("gripper")
    assert "tip" in info.value.available and "tip" in str(info.value)


def test_zero_tilt_tip_height_is_the_stack_of_modules(default_chain):
    p = get_profile("pneutrunk")
    pose = default_chain.model.tip_pose(np.zeros((3, 2)))
    assert pose.translation == pytest.approx([0, 0, 3 * (p.joint_height_m + p.top_offset_m)])


def test_tilt_range_is_model_validity_within_mechanical_and_configured_limits():
    cfg = parse_config("name: c\nmodules:\n  - {}\n  - {tilt_limits_x_deg: [-4, 6]}\n")
    chain = build_chain(cfg)
    v = load_default_model("pneutrunk").validity
    mech = get_profile("pneutrunk")
    expect_x = (max(v.tilt_x_range_deg[0], mech.tilt_limits_x_deg[0]),
                min(v.tilt_x_range_deg[1], mech.tilt_limits_x_deg[1]))
    assert np.degrees(chain.tilt_limits_rad[0, 0]) == pytest.approx(expect_x)
    assert np.degrees(chain.tilt_limits_rad[1, 0]) == pytest.approx(
        (max(-4, expect_x[0]), min(6, expect_x[1])))
    assert np.degrees(chain.tilt_limits_rad[1, 1]) == pytest.approx(
        np.degrees(chain.tilt_limits_rad[0, 1]))
    assert chain.p_agr_range_bar[1] == pytest.approx(v.p_agr_range_bar)


def test_model_file_per_module(tmp_path):
    shutil.copy(default_model_path("pneutrunk"), tmp_path / "ff.json")
    (tmp_path / "c.yaml").write_text("name: c\nmodules:\n  - {feedforward: ff.json}\n  - {}\n")
    from pneutrunk.cascade.config import load_config

    chain = build_chain(load_config(tmp_path / "c.yaml"))
    assert np.array_equal(chain.feedforward[0].coefficients, chain.feedforward[1].coefficients)


def test_payload_and_tool_offset_reach_the_model():
    bare = build_chain(parse_config("name: c\nmodule_count: 2\n"))
    loaded = build_chain(parse_config(
        "name: c\nmodule_count: 2\ntool_offset_m: [0, 0, 0.05]\n"
        "payload: {mass_kg: 1.5, offset_m: [0, 0, 0.02]}\n"))
    assert pin.computeTotalMass(loaded.model.model) - pin.computeTotalMass(bare.model.model) \
        == pytest.approx(1.5)
    dz = loaded.model.tip_pose(np.zeros((2, 2))).translation[2] - \
        bare.model.tip_pose(np.zeros((2, 2))).translation[2]
    assert dz == pytest.approx(0.05)
