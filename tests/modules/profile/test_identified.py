"""The shipped profiles identified from the lab's clouds (modules/profile/data/*.yaml)."""

from pathlib import Path

import numpy as np
import pytest

from pneutrunk.modules.profile.parameters import PNEUTRUNK, available_profiles, get_profile
from pneutrunk.modules.twin.identify import static_map_deg

DATA = Path(__file__).resolve().parents[3].parent / "shared" / "data" / "pneutrunk"
SHIPPED = sorted(n for n in available_profiles() if n.startswith("pneutrunk_m"))


def test_identified_profiles_ship_and_load_by_name():
    assert SHIPPED, "no identified profile ships beside the default"
    for name in SHIPPED:
        profile = get_profile(name)
        assert profile.name == name and profile != PNEUTRUNK


@pytest.mark.parametrize("name", SHIPPED)
def test_identified_map_fits_its_cloud_far_better_than_the_default(name):
    source = DATA / f"data{name[-1]}.xlsx"
    if not source.is_file():
        pytest.skip(f"measured clouds not found at {DATA}")
    from pneutrunk.modules.calibration.pointcloud import load_point_cloud

    cloud = load_point_cloud(source, "p1_bar,p2_bar,p3_bar,alpha_x_deg,alpha_y_deg,skip")
    keep = (np.all(np.abs(cloud.tilts_deg) <= 10.0, axis=1)
            & (cloud.aggregate_bar >= 3.6) & (cloud.aggregate_bar <= 12.0))
    index = np.flatnonzero(keep)[::6]
    p, t = cloud.pressures_bar[index], cloud.tilts_deg[index]
    profile = get_profile(name)
    fitted = np.sqrt(np.mean((static_map_deg(profile, p[:, list(profile.bellows_order)])
                              - t) ** 2))
    default = np.sqrt(np.mean((static_map_deg(PNEUTRUNK, p) - t) ** 2))
    assert fitted < 0.3 * default
