"""The rays' profiles (services/vision_pi/edge_points.py: ``ray_profiles``)."""

from __future__ import annotations

import numpy as np

from skyhold.vision_pi.edge_points import ray_profiles


def test_ray_profiles_sample_a_plane_exactly_and_replicate_the_border() -> None:
    """On the plane 2 u + 3 v (DN, u right, v down) bilinear samples are exact: each
    ray's samples are the plane at start + offset x unit; beyond the image the border
    pixel's value is repeated."""
    v, u = np.mgrid[0:40, 0:50].astype(np.float32)
    image = 2.0 * u + 3.0 * v
    starts = np.array([[10.25, 20.5], [30.0, 5.75]])
    unit = np.array([[0.6, 0.8], [-1.0, 0.0]])
    offsets = np.arange(-3.0, 3.5, 0.5)
    prof = ray_profiles(image, starts, unit, offsets)
    assert prof.shape == (2, offsets.size) and prof.dtype == np.float32
    pu = starts[:, 0:1] + unit[:, 0:1] * offsets[None, :]
    pv = starts[:, 1:2] + unit[:, 1:2] * offsets[None, :]
    assert np.allclose(prof, 2.0 * pu + 3.0 * pv, atol=0.01)
    outside = ray_profiles(image, np.array([[49.0, 10.0]]), np.array([[1.0, 0.0]]), np.array([5.0]))
    assert np.isclose(outside[0, 0], image[10, 49])
