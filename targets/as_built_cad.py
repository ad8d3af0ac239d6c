"""CadQuery solids of the as-built boards and hemispheres (targets/as_built.py's article).

The design's parts come from targets/cad.py (`build_parts`); the board and hemisphere parts are built
as built in their place (the design's are not built), keeping their ids, names, kinds and materials:
  board       a flat box in its as-built frame, or, when bowed, the cylindrical shell between the
              front face (radius R_c, the bow of targets/as_built.py) and the concentric back face
              (R_c -/+ t), extruded over the board's height from its profile (analytic cylinder
              faces: the mesh's measured deviation covers them)
  hemisphere  the half sphere of its as-formed radius on its as-mounted centre and axis
"""
from __future__ import annotations


import cadquery as cq
import numpy as np
from hdtsim.targets.as_built import AsBuiltArticle, AsBuiltBoard
from hdtsim.targets.cad import _place
from hdtsim.targets.config import TargetConfig, wall_rotation_matrix


def board_solid(b: AsBuiltBoard) -> cq.Shape:
    """The board in its own frame (front corners on c = 0): a flat box, or the bowed shell extruded
    along b from its (a, c) profile: the front arc through (0, 0), (W/2, s), (W, 0), the edges at a = 0
    and a = W along c, and the concentric back arc through (W/2, s - t) (no booleans: exact cylinder
    faces, milliseconds a board)."""
    W, H, t, s = b.width_m, b.height_m, b.thickness_m, b.bow_m
    if abs(s) < 1e-9:
        return cq.Solid.makeBox(W, H, t, cq.Vector(0, 0, -t))
    Rc = b.bow_radius_m()
    if s > 0:  # convex: the front is the outer cylinder, axis behind the board
        axis_c, r_back = s - Rc, Rc - t
        c_end = axis_c + np.sqrt(r_back * r_back - W * W / 4)
    else:  # concave: the front is the inner cylinder, axis in front of it
        axis_c, r_back = s + Rc, Rc + t
        c_end = axis_c - np.sqrt(r_back * r_back - W * W / 4)

    def p(a: float, c: float) -> cq.Vector:
        return cq.Vector(float(a), 0.0, float(c))

    edges = [cq.Edge.makeThreePointArc(p(0, 0), p(W / 2, s), p(W, 0)), cq.Edge.makeLine(p(W, 0), p(W, c_end)),
             cq.Edge.makeThreePointArc(p(W, c_end), p(W / 2, s - t), p(0, c_end)), cq.Edge.makeLine(p(0, c_end), p(0, 0))]
    solid = cq.Solid.extrudeLinear(cq.Wire.assembleEdges(edges), [], cq.Vector(0.0, H, 0.0))
    return solid


def as_built_parts(cfg: TargetConfig, article: AsBuiltArticle) -> list:
    """Every part of the design (targets/cad.py), boards and hemispheres as built (the design's
    boards and hemispheres are not built: their as-built shapes go in their place)."""
    from hdtsim.targets.cad import build_parts

    R_w = wall_rotation_matrix(cfg.wall.yaw_deg)
    t_w = np.asarray(cfg.wall.origin_mrf_m, float)
    shapes = {}

    def board(b: AsBuiltBoard):
        return lambda: _place(board_solid(b), R_w @ b.frame.R_wall_board, R_w @ b.frame.origin_wall_m + t_w)

    def hemisphere(i: int):
        def make():
            c = R_w @ article.hemi_center_wall_m[i] + t_w
            n = R_w @ article.hemi_normal_wall[i]
            return cq.Solid.makeSphere(float(article.hemi_radius_m[i]), cq.Vector(*c), cq.Vector(*n), 0, 90, 360)
        return make

    for b in article.boards:
        shapes[f"board_{b.id}"] = board(b)
    for i, h in enumerate(article.layout.ids):
        shapes[f"hemisphere_{h}"] = hemisphere(i)
    return build_parts(cfg, shapes)
