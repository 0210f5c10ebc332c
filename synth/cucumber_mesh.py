"""Procedural cucumbers: a tapered, bent, bumpy, striped mesh with collision capsules.

Seed ``000_ab76e0d81fdef510.txt`` §2.2: slicing cucumbers emptied from a box. Each
cucumber is drawn from its own rng (:func:`make_cucumber`): length, diameter, bend, taper,
bumps and stripes within :class:`ShapeConfig`'s ranges. Frame: centreline midpoint at the
origin, bent in the x–y plane, metres.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import trimesh

from clutterkit.synth.bodies import Capsule


@dataclass
class ShapeConfig:
    """Procedural cucumber shape and skin (sizes of slicing cucumbers; image-plane box
    ratios then span the seed's 0.33–3.00, §2.6.2)."""

    length_m: tuple[float, float] = field(default=(0.17, 0.30), metadata={"min": 0.01})
    """Centreline length range (metres)."""
    diameter_m: tuple[float, float] = field(default=(0.030, 0.048), metadata={"min": 0.001})
    """Largest diameter range (metres)."""
    straight_fraction: float = field(default=0.35, metadata={"min": 0.0, "max": 1.0})
    """Share of nearly straight cucumbers (total bend 0–8°); the rest bend ``bend_deg``."""
    bend_deg: tuple[float, float] = field(default=(10.0, 70.0), metadata={"min": 0.0, "max": 180.0})
    """Total bend of the centreline arc of a bent cucumber (degrees)."""
    taper: tuple[float, float] = field(default=(0.10, 0.35), metadata={"min": 0.0, "max": 0.9})
    """Stem-end thinning (fraction of the radius lost at the stem end)."""
    bumps: tuple[int, int] = field(default=(40, 140), metadata={"min": 0})
    """Number of small skin bumps."""
    bump_height: float = field(default=0.05, metadata={"min": 0.0, "max": 1.0})
    """Bump height as a fraction of the radius."""
    stripes: tuple[int, int] = field(default=(6, 11), metadata={"min": 0})
    """Number of lighter stripes around the skin."""
    rings: int = field(default=36, metadata={"min": 4})
    """Mesh rings along the centreline."""
    sectors: int = field(default=20, metadata={"min": 3})
    """Mesh vertices around each ring."""
    capsules: int = field(default=5, metadata={"min": 1})
    """Collision capsules along the centreline."""
    roughness: float = field(default=0.45, metadata={"min": 0.0, "max": 1.0})
    """PBR roughness (lower = more sheen)."""



@dataclass
class Cucumber:
    """A procedural cucumber in its own frame (metres): the mesh, its collision capsules and
    the cross-section at half the centreline length (centre, unit tangent, radius)."""

    mesh: trimesh.Trimesh
    capsules: list[Capsule]
    mid_center: np.ndarray
    mid_tangent: np.ndarray
    mid_radius: float
    length: float
    bend_deg: float


def _profile(t: np.ndarray, radius: float, taper: float) -> np.ndarray:
    """Radius along the centreline, t ∈ [0, 1] (stem end at 0): blunt ends, stem taper."""
    body = np.clip(1.0 - np.abs(2.0 * t - 1.0) ** 2.5, 0.0, 1.0) ** (1.0 / 2.5)
    return radius * body * (1.0 - taper * (1.0 - t) ** 1.5)


def _tube_faces(n_r: int, n_s: int) -> np.ndarray:
    """Triangles (F, 3) int of a tube of ``n_r`` rings × ``n_s`` sectors (vertex ``r·n_s + k``),
    closed by a fan to the stem tip (vertex ``n_r·n_s``) and the blossom tip (the next),
    counter-clockwise seen from outside."""
    idx = np.arange(n_r * n_s).reshape(n_r, n_s)
    nxt = np.roll(idx, -1, axis=1)
    a, b, cc, d = idx[:-1], nxt[:-1], idx[1:], nxt[1:]
    stem, blossom = n_r * n_s, n_r * n_s + 1
    return np.concatenate([np.stack([a, b, cc], -1).reshape(-1, 3),
                           np.stack([b, d, cc], -1).reshape(-1, 3),
                           np.stack([np.full(n_s, stem), nxt[0], idx[0]], -1),
                           np.stack([np.full(n_s, blossom), idx[-1], nxt[-1]], -1)])


def _skin_colours(rng: np.random.Generator, cfg: ShapeConfig, t: np.ndarray, phi: np.ndarray,
                  bump: np.ndarray) -> np.ndarray:
    """Vertex colours (n_r·n_s + 2, 3) uint8 RGB of the tube (``t`` (n_r,) along it, ``phi``
    (n_s,) around it, ``bump`` (n_r, n_s) in [0, 1]) and its two tips: dark green, lighter
    stripes towards the blossom end, light bumps, a yellowish tip."""
    dark = np.array([rng.uniform(22, 45), rng.uniform(62, 95), rng.uniform(20, 38)])
    light = np.array([rng.uniform(95, 140), rng.uniform(140, 175), rng.uniform(60, 95)])
    n_stripes = int(rng.integers(cfg.stripes[0], cfg.stripes[1] + 1))
    wobble = rng.uniform(0, 2 * np.pi)
    stripe = 0.5 + 0.5 * np.cos(n_stripes * phi[None, :] + 1.5 * np.sin(4 * t[:, None] + wobble))
    stripe = np.clip((stripe - 0.6) / 0.4, 0, 1) * (0.25 + 0.75 * t[:, None])
    mix = np.clip(stripe + 0.35 * bump, 0, 1)[..., None]
    col = dark * (1 - mix) + light * mix
    tip = np.clip((t[:, None] - 0.93) / 0.07, 0, 1)[..., None] * np.array([60.0, 40.0, 0.0])
    col = np.clip(col + tip, 0, 255).reshape(-1, 3)
    tip_cols = np.array([dark * 0.8, light * 0.9 + [30, 20, 0]])
    return np.concatenate([col, np.clip(tip_cols, 0, 255)]).astype(np.uint8)


def make_cucumber(rng: np.random.Generator, cfg: ShapeConfig) -> Cucumber:
    """Draw one cucumber (all randomness from ``rng``); centreline midpoint at the origin,
    bent in the x–y plane, vertex-coloured."""
    length = rng.uniform(*cfg.length_m)
    radius = rng.uniform(*cfg.diameter_m) / 2
    if rng.random() < cfg.straight_fraction:
        bend = rng.uniform(0.0, 8.0)
    else:
        bend = rng.uniform(*cfg.bend_deg)
    taper = rng.uniform(*cfg.taper)
    kappa = math.radians(bend) / length

    def centre(s):
        s = np.asarray(s, float)
        if kappa < 1e-6:
            pts = np.stack([s, np.zeros_like(s), np.zeros_like(s)], -1)
        else:
            pts = np.stack([np.sin(kappa * s) / kappa, (1 - np.cos(kappa * s)) / kappa,
                            np.zeros_like(s)], -1)
        return pts

    def tangent(s):
        s = np.asarray(s, float)
        return np.stack([np.cos(kappa * s), np.sin(kappa * s), np.zeros_like(s)], -1)

    offset = centre(length / 2)
    n_r, n_s = cfg.rings, cfg.sectors
    k = np.arange(n_r)
    t = (1 - np.cos(np.pi * (k + 0.5) / n_r)) / 2  # denser at the tips
    phi = np.linspace(0, 2 * np.pi, n_s, endpoint=False)
    s = t * length
    c, tan = centre(s) - offset, tangent(s)
    normal = np.stack([-tan[:, 1], tan[:, 0], np.zeros(n_r)], -1)
    binormal = np.array([0.0, 0.0, 1.0])
    r = _profile(t, radius, taper)[:, None] * np.ones((1, n_s))
    # bumps: gaussian spots on the (t, phi) grid
    n_bumps = int(rng.integers(cfg.bumps[0], cfg.bumps[1] + 1))
    bt, bp = rng.uniform(0.05, 0.95, n_bumps), rng.uniform(0, 2 * np.pi, n_bumps)
    dt = (t[:, None, None] - bt[None, None, :]) / 0.012
    dp = np.angle(np.exp(1j * (phi[None, :, None] - bp[None, None, :]))) / 0.14
    bump = np.exp(-(dt ** 2) - dp ** 2).sum(-1).clip(0, 1)
    r = r * (1 + cfg.bump_height * bump)
    ring = (np.cos(phi)[None, :, None] * normal[:, None, :]
            + np.sin(phi)[None, :, None] * binormal[None, None, :])
    verts = c[:, None, :] + r[..., None] * ring
    tips = np.stack([centre(0.0) - offset, centre(length) - offset])
    vertices = np.concatenate([verts.reshape(-1, 3), tips])
    faces = _tube_faces(n_r, n_s)
    colors = _skin_colours(rng, cfg, t, phi, bump)
    mesh = trimesh.Trimesh(vertices=vertices, faces=faces, process=False)
    mesh.visual = trimesh.visual.ColorVisuals(
        mesh, vertex_colors=np.concatenate([colors, np.full((len(colors), 1), 255, np.uint8)], 1))
    # collision capsules along the centreline, inside the tips
    t_end = min(0.9 * radius / length, 0.2)
    breaks = np.linspace(t_end, 1 - t_end, cfg.capsules + 1)
    capsules = []
    for t0, t1 in zip(breaks[:-1], breaks[1:], strict=True):
        ts = np.linspace(t0, t1, 5)
        rad = float(_profile(ts, radius, taper).max()) * (1 + cfg.bump_height / 2)
        p0, p1 = centre(t0 * length) - offset, centre(t1 * length) - offset
        capsules.append(Capsule(tuple(p0), tuple(p1), max(rad, 1e-3)))
    return Cucumber(mesh=mesh, capsules=capsules, mid_center=np.zeros(3),
                    mid_tangent=tangent(length / 2), mid_radius=float(_profile(np.array(0.5), radius, taper)),
                    length=float(length), bend_deg=float(bend))


