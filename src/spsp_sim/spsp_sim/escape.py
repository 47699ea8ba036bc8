"""The prey sheep's fixed Voronoi escape strategy, batched.

Each sheep accelerates toward the centroid of its own Voronoi cell, computed among itself and the
live wolves it sees within D_O, and bounded by the arena walls. Moving to the centroid of its
cell keeps the sheep as far from the wolves as its region allows.

With no wolf in sight its cell is the whole arena, so it heads for the arena centre: from there
every wall, and so every wolf that may appear, is as far as it can be. A sheep already at its
centroid applies no force.

The cell is the polygon of the half-planes {x: |x - p| <= |x - q_w|} and the four walls. Its
vertices are the pairwise intersections of the boundary lines that satisfy every constraint;
ordered by angle around the sheep (always strictly inside its own cell), their triangle fan gives
area and centroid. Everything is vectorized over environments and sheep.
"""

from __future__ import annotations

import torch
from torch import Tensor

from spsp_sim import constants as C

_EPS = 1e-9
_FIRST_NEIGHBOURS = 6  # wolves tried first; Voronoi cells have about six neighbours


def _enumerated_cells(p: Tensor, q: Tensor, visible: Tensor) -> tuple[Tensor, Tensor, Tensor]:
    """Centroids [P, 2], vertices [P, K, 2] and their validity [P, K] of P cells.

    p [P, 2] sheep, q [P, W, 2] wolves, visible [P, W] which wolves bound the cell.
    """
    num, dtype, device = p.shape[0], p.dtype, p.device
    normals = torch.where(visible[..., None], 2.0 * (q - p[:, None]), 0.0)  # a.x <= c
    offsets = torch.where(visible, (q * q).sum(-1) - (p * p).sum(-1)[:, None], 1.0)
    h = C.ARENA_HALF_SIDE
    walls = torch.tensor([[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0]], dtype=dtype)
    normals = torch.cat([normals, walls.to(device).expand(num, 4, 2)], dim=1)  # [P, L, 2]
    offsets = torch.cat([offsets, torch.full((num, 4), h, dtype=dtype, device=device)], dim=1)

    num_lines = normals.shape[1]
    i, j = torch.triu_indices(num_lines, num_lines, offset=1, device=device)
    a1, a2, c1, c2 = normals[:, i], normals[:, j], offsets[:, i], offsets[:, j]
    det = a1[..., 0] * a2[..., 1] - a1[..., 1] * a2[..., 0]
    ok = det.abs() > _EPS
    safe_det = torch.where(ok, det, 1.0)
    vertices = torch.stack(
        [
            (c1 * a2[..., 1] - c2 * a1[..., 1]) / safe_det,
            (a1[..., 0] * c2 - a2[..., 0] * c1) / safe_det,
        ],
        dim=-1,
    )  # [P, pairs, 2]
    slack = (
        vertices[..., None, 0] * normals[:, None, :, 0]
        + vertices[..., None, 1] * normals[:, None, :, 1]
        - offsets[:, None, :]
    )  # [P, pairs, L]; broadcasting beats a batched matmul of 2-wide matrices
    scale = 1e-7 * (1.0 + offsets.abs().amax(dim=-1))[:, None, None]
    ok &= (slack <= scale).all(dim=-1)

    rel = vertices - p[:, None]
    angle = torch.where(ok, torch.atan2(rel[..., 1], rel[..., 0]), torch.inf)
    angle, order = angle.sort(dim=-1)
    rel = rel.gather(1, order[..., None].expand_as(rel))
    ok = angle.isfinite()
    nxt = torch.roll(rel, shifts=-1, dims=1)
    nxt = torch.where(torch.roll(ok, shifts=-1, dims=1)[..., None], nxt, rel[:, :1])  # close fan
    area = torch.where(ok, 0.5 * (rel[..., 0] * nxt[..., 1] - rel[..., 1] * nxt[..., 0]), 0.0)
    centre = (rel + nxt) / 3.0  # centroid of triangle (sheep, v_k, v_k+1), relative to the sheep
    centroid = p + (area[..., None] * centre).sum(1) / area.sum(-1, keepdim=True).clamp_min(1e-12)
    return centroid, rel + p[:, None], ok


def voronoi_cell_centroids(sheep: Tensor, wolves: Tensor, visible: Tensor) -> Tensor:
    """Centroids [B, S, 2] of each sheep's arena-bounded Voronoi cell.

    sheep [B, S, 2], wolves [B, W, 2], visible [B, S, W] (which wolves bound each cell).

    Only near wolves can bound a cell. Cells are first built from the nearest k wolves; a
    farther wolf whose half-plane holds every vertex of that polygon cannot cut it (the polygon
    is the convex hull of its vertices). Cells are rebuilt with more wolves only where some
    farther wolf does cut. Exact, and far cheaper than all W wolves' lines when W is large.
    """
    batch, num_sheep, _ = sheep.shape
    num_wolves = wolves.shape[1]
    p = sheep.reshape(-1, 2)
    q = wolves[:, None].expand(batch, num_sheep, num_wolves, 2).reshape(-1, num_wolves, 2)
    seen = visible.reshape(-1, num_wolves)
    dist = torch.where(seen, (q - p[:, None]).norm(dim=-1), torch.inf)
    order = dist.argsort(dim=-1)  # nearest visible wolves first
    q = q.gather(1, order[..., None].expand_as(q))
    seen = seen.gather(1, order)

    centroids = torch.empty_like(p)
    pending = torch.arange(p.shape[0], device=p.device)
    k = min(_FIRST_NEIGHBOURS, num_wolves)
    while True:
        centroid, vertices, ok = _enumerated_cells(p[pending], q[pending, :k], seen[pending, :k])
        centroids[pending] = centroid
        if k == num_wolves:
            break
        pp, far = p[pending][:, None, None, :], q[pending, k:][:, :, None, :]  # [P, F, 1, 2]
        # vertex v violates wolf f's half-plane when it is closer to the wolf than to the sheep
        closer = ((vertices[:, None] - far) ** 2).sum(-1) < ((vertices[:, None] - pp) ** 2).sum(-1)
        cuts = seen[pending, k:] & (closer & ok[:, None]).any(dim=-1)
        pending = pending[cuts.any(dim=-1)]
        if not len(pending):
            break
        k = min(2 * k, num_wolves)
    return centroids.reshape(batch, num_sheep, 2)


def escape_forces(sheep: Tensor, wolves: Tensor, visible: Tensor, accel: Tensor) -> Tensor:
    """Forces [B, S, 2]: full acceleration toward each sheep's cell centroid."""
    direction = voronoi_cell_centroids(sheep, wolves, visible) - sheep
    norm = direction.norm(dim=-1, keepdim=True)
    unit = torch.where(norm > 1e-6, direction / norm.clamp_min(1e-12), 0.0)
    return unit * accel[..., None]
