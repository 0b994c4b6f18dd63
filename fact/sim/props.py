"""Mesh builders for world props: boxes, buildings, cars, trees, poles, wall pieces, fences, rails, ribbons.

Props are triangle soups placed from small unit templates (cheap to instance, no per-object Trimesh);
a ``MeshBuilder`` collects them with a lidar reflectivity per triangle and builds one ``trimesh.Trimesh``.
Positions are base-centred: ``pos`` is the middle of the footprint at the bottom of the prop.
"""

from __future__ import annotations

import numpy as np
import trimesh


def _base_centred(mesh: trimesh.Trimesh) -> tuple[np.ndarray, np.ndarray]:
    v = np.asarray(mesh.vertices, dtype=np.float64).copy()
    v[:, 2] -= v[:, 2].min()
    return v, np.asarray(mesh.faces, dtype=np.int64)


# Unit templates: box and cylinder of height 1 standing on z=0, unit-radius icospheres.
BOX = _base_centred(trimesh.creation.box(extents=(1.0, 1.0, 1.0)))
CYLINDER = _base_centred(trimesh.creation.cylinder(radius=1.0, height=1.0, sections=8))
BLOB_COARSE = (np.asarray(trimesh.creation.icosphere(0).vertices), np.asarray(trimesh.creation.icosphere(0).faces))
BLOB_FINE = (np.asarray(trimesh.creation.icosphere(1).vertices), np.asarray(trimesh.creation.icosphere(1).faces))
# A triangular prism along x (gable roof): ridge at y=0, z=1, eaves at y=+-0.5, z=0.
PRISM = (
    np.array([[x, y, z] for x in (-0.5, 0.5) for (y, z) in ((-0.5, 0.0), (0.5, 0.0), (0.0, 1.0))], dtype=np.float64),
    np.array([[0, 2, 1], [3, 4, 5], [0, 1, 4], [0, 4, 3], [1, 2, 5], [1, 5, 4], [2, 0, 3], [2, 3, 5]]),
)


def rot_z(yaw: float) -> np.ndarray:
    """3x3 rotation about z."""
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


class MeshBuilder:
    """Collects triangle soups with a reflectivity per part; builds one Trimesh and a per-face reflectivity."""

    def __init__(self) -> None:
        self._v: list[np.ndarray] = []
        self._f: list[np.ndarray] = []
        self._r: list[np.ndarray] = []
        self._n = 0

    @property
    def n_faces(self) -> int:
        return sum(len(f) for f in self._f)

    def add(self, vertices: np.ndarray, faces: np.ndarray, reflectivity: float) -> None:
        """Append one part (vertices in world coordinates)."""
        self._v.append(np.asarray(vertices, dtype=np.float64))
        self._f.append(np.asarray(faces, dtype=np.int64) + self._n)
        self._r.append(np.full(len(faces), reflectivity, dtype=np.float32))
        self._n += len(vertices)

    def place(self, template, scale, yaw: float, pos, reflectivity: float) -> None:
        """Append a template scaled (per axis), turned by yaw and moved to pos."""
        v, f = template
        self.add(
            (v * np.asarray(scale, dtype=np.float64)) @ rot_z(yaw).T + np.asarray(pos, dtype=np.float64),
            f,
            reflectivity,
        )

    def build(self) -> tuple[trimesh.Trimesh, np.ndarray]:
        """One mesh (face order kept, no vertex merging) and its (F,) reflectivity."""
        if not self._f:
            raise ValueError("empty world mesh")
        mesh = trimesh.Trimesh(np.concatenate(self._v), np.concatenate(self._f), process=False)
        return mesh, np.concatenate(self._r)


def box(mb: MeshBuilder, pos, size, yaw: float, reflectivity: float, taper: float = 1.0) -> None:
    """Oriented box (length along yaw, width, height); taper < 1 shrinks the top face (car cabins)."""
    v, f = BOX
    if taper != 1.0:
        v = v.copy()
        v[v[:, 2] > 0.5, :2] *= taper
    mb.place((v, f), size, yaw, pos, reflectivity)


def segment_box(mb: MeshBuilder, p0, p1, z0: float, height: float, thickness: float, reflectivity: float) -> None:
    """Vertical slab from xy point p0 to p1 (a wall, fence panel or rail piece) with its base at z0."""
    d = np.asarray(p1, dtype=np.float64) - np.asarray(p0, dtype=np.float64)
    mid = (np.asarray(p0) + np.asarray(p1)) / 2.0
    box(mb, (mid[0], mid[1], z0), (np.hypot(*d), thickness, height), float(np.arctan2(d[1], d[0])), reflectivity)


def building(
    mb: MeshBuilder,
    rng: np.random.Generator,
    pos,
    yaw: float,
    frontage: float,
    depth: float,
    height: float,
    *,
    l_shape_p: float = 0.3,
    gable: bool = False,
    ledges: bool = False,
    relief: bool = False,
) -> None:
    """A building whose street facade faces -y of its yaw frame: rectangle or L footprint, flat or gable roof;
    ``relief`` gives the street facade piers, spandrels and dark window panes (see ``facade_relief``)."""
    refl = float(rng.uniform(0.25, 0.6))
    R = rot_z(yaw)
    base = np.asarray(pos, dtype=np.float64)
    # Body: pos is the middle of the street facade; the body extends +depth behind it.
    box(mb, base + R @ (0.0, depth / 2, 0.0), (frontage, depth, height), yaw, refl)
    if rng.random() < l_shape_p:
        wing_w = frontage * rng.uniform(0.3, 0.6)
        wing_d = depth * rng.uniform(0.3, 0.6)
        side = rng.choice([-1.0, 1.0])
        centre = (side * (frontage / 2 - wing_w / 2), depth + wing_d / 2 - 0.1, 0.0)
        box(mb, base + R @ centre, (wing_w, wing_d, height * rng.uniform(0.6, 1.0)), yaw, refl)
    if gable:
        rise = min(frontage, depth) * rng.uniform(0.25, 0.45)
        mb.place(
            PRISM, (frontage + 0.6, depth + 0.6, rise), yaw, base + R @ (0.0, depth / 2, height), rng.uniform(0.1, 0.3)
        )
    if ledges and height > 6.0:
        # Balconies / cornices on the street facade: horizontal slabs that break the flat wall.
        for z in np.arange(3.0, height - 1.0, 3.0 * rng.integers(1, 3)):
            if rng.random() < 0.6:
                w = frontage * rng.uniform(0.3, 0.95)
                off = rng.uniform(-(frontage - w) / 2, (frontage - w) / 2)
                d = rng.uniform(0.3, 1.3)
                box(mb, base + R @ (off, -d / 2, z), (w, d, rng.uniform(0.15, 1.0)), yaw, refl * 0.8)
    if relief:
        facade_relief(mb, rng, base, yaw, frontage, height, refl)


def facade_relief(mb: MeshBuilder, rng: np.random.Generator, base, yaw: float, frontage: float, height: float, refl):
    """Relief of a street facade (the plane y=0 of the yaw frame, facing -y): piers between window bays and
    spandrels between floors standing 8-35 cm proud of the wall, and a dark pane in every opening, so that a
    half-metre patch of facade is not one plane (real facades are 2-6 cm thick at that scale, flat boxes ~1 cm)."""
    R = rot_z(yaw)
    base = np.asarray(base, dtype=np.float64)
    floor_h, bay_w = rng.uniform(2.8, 3.6), rng.uniform(1.8, 3.5)
    depth, pier_w = rng.uniform(0.08, 0.35), rng.uniform(0.3, 0.8)
    spandrel_h, spandrel_d = rng.uniform(0.6, 1.2), depth * rng.uniform(0.5, 1.0)
    n_bays = max(1, int(frontage // bay_w))
    bay_w = frontage / n_bays
    for i in range(n_bays + 1):  # piers at the bay bounds, the full height
        x = -frontage / 2 + i * bay_w
        x = min(max(x, -frontage / 2 + pier_w / 2), frontage / 2 - pier_w / 2)
        box(mb, base + R @ (x, -depth / 2, 0.0), (pier_w, depth, height), yaw, refl)
    floors = np.arange(floor_h, height - 0.5, floor_h)
    for z in floors:  # spandrel under each upper floor's windows
        box(mb, base + R @ (0.0, -spandrel_d / 2, z - spandrel_h / 2), (frontage, spandrel_d, spandrel_h), yaw, refl)
    pane_w = bay_w - pier_w
    for z0 in np.concatenate([[0.3], floors + spandrel_h / 2]):  # glass: a weak, often missing return
        top = min(z0 + floor_h - spandrel_h - 0.1, height - 0.3)
        if top - z0 < 0.5 or pane_w < 0.3:
            continue
        for i in range(n_bays):
            x = -frontage / 2 + (i + 0.5) * bay_w
            box(mb, base + R @ (x, -0.01, z0), (pane_w, 0.02, top - z0), yaw, float(rng.uniform(0.02, 0.08)))


def car(mb: MeshBuilder, rng: np.random.Generator, pos, yaw: float) -> None:
    """A parked car: body on wheels (ground clearance lets rays pass under), tapered cabin with dark glass."""
    kind = rng.choice(["sedan", "suv", "van"], p=[0.6, 0.3, 0.1])
    length, width, body_h, cabin_h = {
        "sedan": (rng.uniform(4.2, 4.9), rng.uniform(1.75, 1.9), 0.75, 0.55),
        "suv": (rng.uniform(4.4, 5.0), rng.uniform(1.85, 2.0), 0.95, 0.7),
        "van": (rng.uniform(5.0, 5.6), rng.uniform(1.9, 2.05), 1.3, 0.8),
    }[kind]
    clearance, wheel_r = 0.3, 0.33
    R, base = rot_z(yaw), np.asarray(pos, dtype=np.float64)
    paint = float(rng.uniform(0.1, 0.85))
    box(mb, base + (0.0, 0.0, clearance), (length, width, body_h), yaw, paint)
    cabin_l = length * (0.5 if kind == "sedan" else 0.7)
    cabin_x = -0.1 * length if kind == "sedan" else -0.1
    box(mb, base + R @ (cabin_x, 0.0, clearance + body_h), (cabin_l, width * 0.92, cabin_h), yaw, 0.06, taper=0.85)
    for sx in (-1, 1):
        for sy in (-1, 1):
            centre = base + R @ (sx * (length / 2 - 0.85), sy * (width / 2 - 0.12), wheel_r)
            v, f = CYLINDER
            v = (v - (0, 0, 0.5)) * (wheel_r, wheel_r, 0.22)
            v = v[:, [0, 2, 1]]  # axle along y
            mb.add(v @ R.T + centre, f, 0.05)


def pole(
    mb: MeshBuilder, pos, height: float, *, radius: float = 0.1, arm: float = 0.0, reflectivity: float = 0.5
) -> None:
    """A pole (lamp post, sign post); arm > 0 adds a horizontal lamp arm towards +x at the top."""
    mb.place(CYLINDER, (radius, radius, height), 0.0, pos, reflectivity)
    if arm > 0:
        box(mb, np.asarray(pos) + (arm / 2, 0.0, height - 0.15), (arm, 0.15, 0.15), 0.0, reflectivity)


def sign(mb: MeshBuilder, pos, yaw: float, height: float = 2.2, width: float = 0.8) -> None:
    """A retro-reflective traffic sign on a post."""
    pole(mb, pos, height + width, radius=0.04)
    box(mb, np.asarray(pos) + (0.0, 0.0, height), (0.03, width, width), yaw, 0.95)


def tree(mb: MeshBuilder, rng: np.random.Generator, pos, height: float) -> None:
    """A tree: trunk plus a crown of a few irregular blobs (gaps between blobs make it porous)."""
    pos = np.asarray(pos, dtype=np.float64)
    trunk_h = max(2.5, height * rng.uniform(0.3, 0.5))  # crowns start above a vehicle's roof
    mb.place(CYLINDER, (rng.uniform(0.12, 0.3),) * 2 + (trunk_h + 0.5,), 0.0, pos, 0.35)
    crown_r = max(1.0, (height - trunk_h) / 2)
    for k in range(int(rng.integers(2, 5))):
        v, f = BLOB_FINE if k == 0 else BLOB_COARSE
        r = crown_r * rng.uniform(0.55, 0.9)
        off = np.clip(rng.normal(0, crown_r * 0.3, 2), -r / 2, r / 2)
        centre = pos + (off[0], off[1], trunk_h + 1.1 * r + rng.uniform(0, 0.4 * crown_r))
        v = v * r * rng.uniform(0.8, 1.2, 3) * rng.uniform(0.85, 1.15, (len(v), 1))
        mb.add(v + centre, f, float(rng.uniform(0.35, 0.6)))


def bush(mb: MeshBuilder, rng: np.random.Generator, pos, size: float) -> None:
    """A low irregular bush or hedge blob."""
    v, f = BLOB_COARSE
    v = (
        v
        * (size * rng.uniform(0.8, 1.3), size * rng.uniform(0.8, 1.3), size * 0.6)
        * rng.uniform(0.85, 1.15, (len(v), 1))
    )
    mb.add(v + np.asarray(pos, dtype=np.float64) + (0, 0, size * 0.4), f, float(rng.uniform(0.35, 0.55)))


def fence_piece(mb: MeshBuilder, p0, p1, z0: float, height: float, *, solid: bool, reflectivity: float = 0.4) -> None:
    """One fence bay: a solid panel, or a post with two rails (mostly see-through)."""
    if solid:
        segment_box(mb, p0, p1, z0, height, 0.04, reflectivity)
        return
    pole(mb, (p0[0], p0[1], z0), height, radius=0.05, reflectivity=reflectivity)
    for z in (0.35 * height, 0.9 * height):
        segment_box(mb, p0, p1, z0 + z, 0.08, 0.04, reflectivity)


def guard_rail_piece(mb: MeshBuilder, p0, p1, z0: float) -> None:
    """One guard-rail bay: a post and a W-beam at 0.45-0.75 m."""
    box(mb, (p0[0], p0[1], z0), (0.12, 0.12, 0.75), 0.0, 0.6)
    segment_box(mb, p0, p1, z0 + 0.45, 0.32, 0.06, 0.75)


def ribbon(
    mb: MeshBuilder, points: np.ndarray, normals: np.ndarray, profile: np.ndarray, z: np.ndarray, reflectivity: float
) -> None:
    """A strip along a polyline with a cross-section profile: (K,2) points, (K,2) unit normals,
    (P,2) profile (lateral offset, height above z), (K,) base heights; makes a curb or sidewalk."""
    K, P = len(points), len(profile)
    if K < 2:
        return
    xy = points[:, None, :] + profile[None, :, 0, None] * normals[:, None, :]
    zz = z[:, None] + profile[None, :, 1]
    v = np.concatenate([xy, zz[..., None]], axis=2).reshape(-1, 3)
    k, p = np.meshgrid(np.arange(K - 1), np.arange(P - 1), indexing="ij")
    a = (k * P + p).ravel()
    b, c, d = a + P, a + 1, a + P + 1
    mb.add(v, np.concatenate([np.stack([a, b, c], 1), np.stack([c, b, d], 1)]), reflectivity)
