"""Shared fixtures of the calibration tests: the real data folder, exact synthetic clouds."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from pneutrunk.modules.calibration.pointcloud import PointCloud

LAB_COLUMNS = "p1_bar,p2_bar,p3_bar,alpha_x_deg,alpha_y_deg,skip"


def known_pressures(ax: np.ndarray, ay: np.ndarray, agr: np.ndarray) -> np.ndarray:
    """Known eq.-10 surfaces whose coefficients are cubic in P_agr; P1 + P2 + P3 = P_agr."""
    s = agr / 9.0
    p1 = agr / 3 + (0.11 - 0.02 * s) * ay + 0.004 * ax * ay - 0.0012 * ay * ay * s \
        + 0.0007 * ax * ax + 0.003 * s ** 3 * ax
    p2 = agr / 3 - 0.095 * ax - 0.055 * ay * (1 + 0.1 * s ** 2) + 0.0009 * ax * ax \
        - 0.002 * ax * ay + 0.0004 * ay * ay
    return np.stack([p1, p2, agr - p1 - p2], axis=-1)


@pytest.fixture(scope="session")
def data_dir() -> Path:
    """The shared real point clouds (skips when absent)."""
    path = Path(__file__).resolve().parents[2].parent / "shared" / "data" / "pneutrunk"
    if not (path / "data1.xlsx").exists():
        pytest.skip(f"real PneuTrunk data not found at {path}")
    return path


@pytest.fixture(scope="session")
def exact_levels() -> tuple[float, ...]:
    return tuple(float(v) for v in np.round(3.6 + 0.6 * np.arange(12), 9))


@pytest.fixture(scope="session")
def exact_cloud(exact_levels) -> PointCloud:
    """Points exactly on :func:`known_pressures` at every node of a 1-deg grid and level."""
    g = np.arange(-10.0, 10.01, 1.0)
    ax, ay, agr = np.meshgrid(g, g, np.array(exact_levels), indexing="ij")
    ax, ay, agr = ax.ravel(), ay.ravel(), agr.ravel()
    return PointCloud.from_arrays(np.c_[ax, ay], known_pressures(ax, ay, agr), "exact synthetic")
