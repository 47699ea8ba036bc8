"""The sheep's escape direction against an exact bounded Voronoi computation with scipy."""

from __future__ import annotations

import numpy as np
import torch
from scipy.spatial import ConvexHull, Voronoi

from spsp_sim.escape import escape_forces, voronoi_cell_centroids


def scipy_cell_centroid(sheep: np.ndarray, wolves: np.ndarray) -> np.ndarray:
    """Centroid of the sheep's Voronoi cell in [-1, 1]^2, by mirroring every site in the walls."""
    sites = np.vstack([sheep[None], wolves])
    mirrored = [sites]
    for axis in (0, 1):
        for wall in (-1.0, 1.0):
            m = sites.copy()
            m[:, axis] = 2 * wall - m[:, axis]
            mirrored.append(m)
    vor = Voronoi(np.vstack(mirrored))
    region = vor.regions[vor.point_region[0]]
    assert -1 not in region
    hull = ConvexHull(vor.vertices[region])
    pts = hull.points[hull.vertices]
    x, y = pts[:, 0], pts[:, 1]
    cross = x * np.roll(y, -1) - np.roll(x, -1) * y
    area = cross.sum() / 2
    return np.array(
        [((x + np.roll(x, -1)) * cross).sum(), ((y + np.roll(y, -1)) * cross).sum()]
    ) / (6 * area)


def test_centroids_match_scipy_on_random_scenes() -> None:
    rng = np.random.default_rng(0)
    for trial in range(200):
        num_wolves = 1 + trial % 6
        sheep = rng.uniform(-0.95, 0.95, 2)
        wolves = rng.uniform(-0.95, 0.95, (num_wolves, 2))
        got = voronoi_cell_centroids(
            torch.tensor(sheep[None, None], dtype=torch.float64),
            torch.tensor(wolves[None], dtype=torch.float64),
            torch.ones(1, 1, num_wolves, dtype=torch.bool),
        )[0, 0].numpy()
        np.testing.assert_allclose(got, scipy_cell_centroid(sheep, wolves), atol=1e-7)


def test_unseen_wolves_do_not_bound_the_cell() -> None:
    sheep = torch.tensor([[[0.3, -0.2]]])
    wolves = torch.tensor([[[0.5, 0.5], [-0.5, 0.1]]])
    alone = voronoi_cell_centroids(sheep, wolves, torch.zeros(1, 1, 2, dtype=torch.bool))
    assert torch.allclose(alone, torch.zeros(1, 1, 2), atol=1e-6)  # whole arena: its centre
    one = voronoi_cell_centroids(sheep, wolves, torch.tensor([[[True, False]]]))
    expected = scipy_cell_centroid(np.array([0.3, -0.2]), np.array([[0.5, 0.5]]))
    np.testing.assert_allclose(one[0, 0].numpy(), expected, atol=1e-5)


def test_escape_force_points_to_the_centroid_at_full_acceleration() -> None:
    sheep = torch.tensor([[[0.0, 0.0]]])
    wolves = torch.tensor([[[0.5, 0.0]]])
    force = escape_forces(
        sheep, wolves, torch.ones(1, 1, 1, dtype=torch.bool), torch.tensor([[4.0]])
    )
    assert torch.allclose(force, torch.tensor([[[-4.0, 0.0]]]), atol=1e-6)
