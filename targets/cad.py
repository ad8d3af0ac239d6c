"""CadQuery builders of the test article, every part a solid placed in the MRF.

Parts carry a stable integer id (1-based; 0 means "nothing"), a name, a kind and a material,
so every rendered face and every LIDAR hit knows what it hit.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Mapping

import cadquery as cq
import numpy as np
from OCP.BRepBuilderAPI import BRepBuilderAPI_Transform
from OCP.gp import gp_Trsf

from hdtsim.targets.config import TargetConfig, wall_rotation_matrix
from hdtsim.targets.geometry import board_frame, hemisphere_centers_wall, resolve_hemispheres


@dataclass(frozen=True)
class Part:
    id: int
    name: str
    kind: str
    material: str
    shape: cq.Shape


def _trsf(R: np.ndarray, t: np.ndarray) -> gp_Trsf:
    trsf = gp_Trsf()
    v = [float(x) for i in range(3) for x in (R[i, 0], R[i, 1], R[i, 2], t[i])]
    trsf.SetValues(*v)
    return trsf


def _place(shape: cq.Shape, R: np.ndarray, t: np.ndarray) -> cq.Shape:
    """Rigidly move a shape (BRepBuilderAPI_Transform with copy: surfaces stay analytic)."""
    return cq.Shape.cast(BRepBuilderAPI_Transform(shape.wrapped, _trsf(R, t), True).Shape())


def build_parts(cfg: TargetConfig, shapes: Mapping[str, Callable[[], cq.Shape]] | None = None) -> list[Part]:
    """Every part of the design, in id order. `shapes`: builders of the boards' and hemispheres'
    shapes by part name (targets.as_built_cad's as-built ones), used instead of the design's (which
    are then not built at all)."""
    shapes = shapes or {}
    wall = cfg.wall
    R_w = wall_rotation_matrix(wall.yaw_deg)
    t_w = np.asarray(wall.origin_mrf_m, float)
    parts: list[Part] = []

    def add(name: str, kind: str, material: str, shape: cq.Shape) -> None:
        parts.append(Part(len(parts) + 1, name, kind, material, shape))

    # sea vans: boxes behind the face plane w = 0 (wall frame), then into the MRF
    vc = wall.van
    for j in range(wall.count_up):
        for i in range(wall.count_along):
            u0 = i * (vc.length_m + wall.gap_along_m)
            v0 = j * (vc.height_m + wall.gap_up_m)
            box = cq.Solid.makeBox(vc.length_m, vc.height_m, vc.depth_m, cq.Vector(u0, v0, -vc.depth_m))
            add(f"van_{i}_{j}", "van", wall.material, _place(box, R_w, t_w))

    # boards: the board frame has its origin at the front face's lower-left corner
    for b in cfg.boards:
        name = f"board_{b.id}"
        if name in shapes:
            add(name, "board", b.material, shapes[name]())
            continue
        fr = board_frame(b)
        box = cq.Solid.makeBox(b.width_m, b.height_m, b.thickness_m, cq.Vector(0, 0, -b.thickness_m))
        R = R_w @ fr.R_wall_board
        t = R_w @ fr.origin_wall_m + t_w
        add(name, "board", b.material, _place(box, R, t))

    # hemispheres: flat side on the board face, dome along the board normal
    layout = resolve_hemispheres(cfg)
    c_wall, n_wall = hemisphere_centers_wall(cfg, layout)
    for hid, c, n, r, mat in zip(layout.ids, c_wall, n_wall, layout.radius_m, layout.materials):
        if f"hemisphere_{hid}" in shapes:
            add(f"hemisphere_{hid}", "hemisphere", mat, shapes[f"hemisphere_{hid}"]())
            continue
        c_m = R_w @ c + t_w
        n_m = R_w @ n
        sph = cq.Solid.makeSphere(float(r), cq.Vector(*c_m), cq.Vector(*n_m), 0, 90, 360)
        add(f"hemisphere_{hid}", "hemisphere", mat, sph)

    # lights: glowing spheres; pole-mounted ones get a galvanised pole from the ground
    poles: dict[tuple[float, float], float] = {}
    for lt in cfg.lights:
        p = R_w @ np.asarray(lt.position_m, float) + t_w
        add(f"light_{lt.id}", "light", "lamp", cq.Solid.makeSphere(lt.radius_m, cq.Vector(*p), angleDegrees1=-90))
        if lt.mount == "pole":
            key = (round(lt.position_m[0], 6), round(lt.position_m[2], 6))
            poles[key] = max(poles.get(key, 0.0), lt.position_m[1] - lt.radius_m)
    for (u, w), top in sorted(poles.items()):
        base = R_w @ np.array([u, 0.0, w]) + t_w
        pole_r = 0.04
        cyl = cq.Solid.makeCylinder(pole_r, max(top - 0.0, 1e-3), cq.Vector(*base), cq.Vector(0, 1, 0))
        add(f"pole_u{u:g}_w{w:g}", "pole", "galvanised_steel", cyl)

    # track: two rails along +z, monuments beside them (one compound part)
    tr = cfg.track
    for side, x in (("left", tr.gauge_m / 2), ("right", -tr.gauge_m / 2)):
        rail = cq.Solid.makeBox(tr.rail_width_m, tr.rail_height_m, tr.length_m,
                                cq.Vector(x - tr.rail_width_m / 2, 0.0, 0.0))
        add(f"rail_{side}", "rail", "rail_steel", rail)
    mon_z = np.arange(0.0, tr.length_m + 1e-9, tr.monument_spacing_m)
    discs = [cq.Solid.makeCylinder(tr.monument_radius_m, 0.002,
                                   cq.Vector(tr.monument_offset_x_m, -0.002, float(z)), cq.Vector(0, 1, 0))
             for z in mon_z]
    add("monuments", "monuments", "galvanised_steel", cq.Compound.makeCompound(discs))

    # the LDM stand: a post with the instrument head at the range centre
    ldm = np.asarray(cfg.ldm.range_centre_mrf_m, float)
    s = cfg.ldm.post_width_m
    post = cq.Solid.makeBox(s, max(ldm[1] - 0.15, 0.05), s, cq.Vector(ldm[0] - s / 2, 0.0, ldm[2] - s / 2 + 0.3))
    head = cq.Solid.makeBox(0.25, 0.3, 0.3, cq.Vector(ldm[0] - 0.125, ldm[1] - 0.15, ldm[2]))
    add("ldm_stand", "ldm_stand", "painted_steel", cq.Compound.makeCompound([post, head]))
    return parts


# colour of a part whose material has no albedo (a material table without it): mid grey
DEFAULT_RGB = (0.5, 0.5, 0.5)


def assembly(parts: list[Part], colors_rgb: dict[str, tuple[float, float, float]] | None = None) -> cq.Assembly:
    """The parts as one CadQuery assembly: one named, coloured solid (or compound) per part. A part's
    colour is its material's visible albedo (`colors_rgb[material]`, linear RGB in [0, 1])."""
    colors_rgb = colors_rgb or {}
    assy = cq.Assembly(name="hdt_target")
    for p in parts:
        r, g, b = (float(c) for c in colors_rgb.get(p.material, DEFAULT_RGB))
        assy.add(p.shape, name=p.name, color=cq.Color(r, g, b))
    return assy
