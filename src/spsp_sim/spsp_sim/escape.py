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


def voronoi_cell_centroids(sheep: Tensor, wolves: Tensor, visible: Tensor) -> Tensor:
    """Centroids [B, S, 2] of each sheep's arena-bounded Voronoi cell.

    sheep [B, S, 2], wolves [B, W, 2], visible [B, S, W] (which wolves bound each cell).
    """
    batch, num_sheep, _ = sheep.shape
    dtype, device = sheep.dtype, sheep.device
    p = sheep[:, :, None, :]  # [B, S, 1, 2]
    q = wolves[:, None, :, :]  # [B, 1, W, 2]
    normals = 2.0 * (q - p)  # a.x <= c
    offsets = (q * q).sum(-1) - (p * p).sum(-1)
    normals = torch.where(visible[..., None], normals, 0.0)
    offsets = torch.where(visible, offsets, 1.0)  # 0.x <= 1: always holds, never intersects
    h = C.ARENA_HALF_SIDE
    wall_normals = torch.tensor([[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0]], dtype=dtype)
    wall_normals = wall_normals.to(device).expand(batch, num_sheep, 4, 2)
    normals = torch.cat([normals, wall_normals], dim=2)  # [B, S, L, 2]
    offsets = torch.cat(
        [offsets, torch.full((batch, num_sheep, 4), h, dtype=dtype, device=device)], 2
    )

    num_lines = normals.shape[2]
    i, j = torch.triu_indices(num_lines, num_lines, offset=1, device=device)
    a1, a2 = normals[:, :, i], normals[:, :, j]  # [B, S, P, 2]
    c1, c2 = offsets[:, :, i], offsets[:, :, j]
    det = a1[..., 0] * a2[..., 1] - a1[..., 1] * a2[..., 0]
    ok = det.abs() > _EPS
    safe_det = torch.where(ok, det, 1.0)
    vx = (c1 * a2[..., 1] - c2 * a1[..., 1]) / safe_det
    vy = (a1[..., 0] * c2 - a2[..., 0] * c1) / safe_det
    vertices = torch.stack([vx, vy], dim=-1)  # [B, S, P, 2]
    slack = torch.einsum("bspd,bsld->bspl", vertices, normals) - offsets[:, :, None, :]
    scale = 1e-7 * (1.0 + offsets.abs().amax(dim=-1))[:, :, None, None]
    ok &= (slack <= scale).all(dim=-1)

    rel = vertices - p
    angle = torch.where(ok, torch.atan2(rel[..., 1], rel[..., 0]), torch.inf)
    angle, order = angle.sort(dim=-1)
    rel = rel.gather(2, order[..., None].expand_as(rel))
    ok = angle.isfinite()
    nxt = torch.roll(rel, shifts=-1, dims=2)
    nxt_ok = torch.roll(ok, shifts=-1, dims=2)
    nxt = torch.where(nxt_ok[..., None], nxt, rel[:, :, :1])  # close the fan on the first vertex
    area = 0.5 * (rel[..., 0] * nxt[..., 1] - rel[..., 1] * nxt[..., 0])
    area = torch.where(ok, area, 0.0)
    centre = (rel + nxt) / 3.0  # triangle (0, v_k, v_k+1) centroid, relative to the sheep
    total = area.sum(-1, keepdim=True)
    centroid_rel = (area[..., None] * centre).sum(2) / total.clamp_min(1e-12)
    return sheep + centroid_rel


def escape_forces(sheep: Tensor, wolves: Tensor, visible: Tensor, accel: Tensor) -> Tensor:
    """Forces [B, S, 2]: full acceleration toward each sheep's cell centroid."""
    direction = voronoi_cell_centroids(sheep, wolves, visible) - sheep
    norm = direction.norm(dim=-1, keepdim=True)
    unit = torch.where(norm > 1e-6, direction / norm.clamp_min(1e-12), 0.0)
    return unit * accel[..., None]
