"""Tessellation of the CAD parts into one triangle mesh with a part id per face, and the measured
deviation of that mesh from the analytic surfaces.

Traps handled here (measured): the tolerance is absolute (isRelative=False, not relative to edge
length); OCC caches a shape's triangulation, so the shape is cleaned before meshing; the angular
deflection is an upper bound of its own, so it is set loose enough that the linear tolerance
decides on curved parts; nodes are read from BRep_Tool.Triangulation per face into numpy.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from OCP.BRep import BRep_Tool
from OCP.BRepAdaptor import BRepAdaptor_Surface
from OCP.BRepMesh import BRepMesh_IncrementalMesh
from OCP.BRepTools import BRepTools
from OCP.GeomAbs import GeomAbs_Cylinder, GeomAbs_Plane, GeomAbs_Sphere
from OCP.TopAbs import TopAbs_FACE, TopAbs_REVERSED
from OCP.TopExp import TopExp_Explorer
from OCP.TopLoc import TopLoc_Location
from OCP.TopoDS import TopoDS

from hdtsim.targets.cad import Part
from hdtsim.core.meshdata import TriMesh


@dataclass(frozen=True)
class Deviation:
    """Maximum distance from the mesh (sampled inside triangles, not only vertices) to the analytic
    surface of the face each triangle came from, overall and per part kind."""

    max_m: float
    by_kind_m: dict[str, float]
    n_samples: int


# barycentric sample points inside each triangle: vertices, edge midpoints, centroid and an inner ring
_BARY = np.array([[1, 0, 0], [0, 1, 0], [0, 0, 1], [0.5, 0.5, 0], [0, 0.5, 0.5], [0.5, 0, 0.5],
                  [1 / 3, 1 / 3, 1 / 3], [2 / 3, 1 / 6, 1 / 6], [1 / 6, 2 / 3, 1 / 6], [1 / 6, 1 / 6, 2 / 3],
                  [0.25, 0.25, 0.5], [0.25, 0.5, 0.25], [0.5, 0.25, 0.25]])


def _face_arrays(face) -> tuple[np.ndarray, np.ndarray] | None:
    loc = TopLoc_Location()
    tri = BRep_Tool.Triangulation_s(face, loc)
    if tri is None:
        return None
    n_nodes, n_tris = tri.NbNodes(), tri.NbTriangles()
    nodes = np.array([tri.Node(i).Coord() for i in range(1, n_nodes + 1)], float).reshape(-1, 3)
    tris = np.array([tri.Triangle(i).Get() for i in range(1, n_tris + 1)], np.int64).reshape(-1, 3) - 1
    if not loc.IsIdentity():
        trsf = loc.Transformation()
        M = np.array([[trsf.Value(r, c) for c in range(1, 5)] for r in range(1, 4)])
        nodes = nodes @ M[:, :3].T + M[:, 3]
    if face.Orientation() == TopAbs_REVERSED:
        tris = tris[:, [0, 2, 1]]
    return nodes, tris


def _surface_distance(face, pts: np.ndarray) -> np.ndarray:
    """Distance of points to the face's analytic surface (plane, sphere, cylinder)."""
    ad = BRepAdaptor_Surface(face)
    kind = ad.GetType()
    if kind == GeomAbs_Plane:
        pl = ad.Plane()
        o = np.array(pl.Location().Coord())
        n = np.array(pl.Axis().Direction().Coord())
        return np.abs((pts - o) @ n)
    if kind == GeomAbs_Sphere:
        sp = ad.Sphere()
        c = np.array(sp.Location().Coord())
        return np.abs(np.linalg.norm(pts - c, axis=1) - sp.Radius())
    if kind == GeomAbs_Cylinder:
        cy = ad.Cylinder()
        o = np.array(cy.Location().Coord())
        a = np.array(cy.Axis().Direction().Coord())
        d = pts - o
        radial = d - np.outer(d @ a, a)
        return np.abs(np.linalg.norm(radial, axis=1) - cy.Radius())
    raise NotImplementedError(f"no analytic distance for surface type {kind}")


def tessellate(parts: list[Part], tolerance_m: float, angular_tolerance_rad: float = 0.5,
               measure: bool = True) -> tuple[TriMesh, Deviation]:
    """Mesh every part at an absolute linear tolerance; report the measured deviation."""
    all_v, all_f, all_id = [], [], []
    dev_by_kind: dict[str, float] = {}
    n_samples = 0
    offset = 0
    for part in parts:
        shape = part.shape.wrapped
        BRepTools.Clean_s(shape)  # drop any cached triangulation
        BRepMesh_IncrementalMesh(shape, tolerance_m, False, angular_tolerance_rad, False)
        exp = TopExp_Explorer(shape, TopAbs_FACE)
        worst = dev_by_kind.get(part.kind, 0.0)
        while exp.More():
            face = TopoDS.Face_s(exp.Current())
            exp.Next()
            arr = _face_arrays(face)
            if arr is None:
                continue
            nodes, tris = arr
            if measure and len(tris):
                pts = np.einsum("sk,tkd->tsd", _BARY, nodes[tris]).reshape(-1, 3)
                worst = max(worst, float(_surface_distance(face, pts).max()))
                n_samples += len(pts)
            all_v.append(nodes)
            all_f.append(tris + offset)
            all_id.append(np.full(len(tris), part.id, np.int32))
            offset += len(nodes)
        dev_by_kind[part.kind] = worst
    mesh = TriMesh(np.concatenate(all_v), np.concatenate(all_f), np.concatenate(all_id))
    dev = Deviation(max(dev_by_kind.values(), default=0.0), dev_by_kind, n_samples)
    return mesh, dev


def tessellate_within(parts: list[Part], tolerance_m: float, angular_tolerance_rad: float = 0.5,
                      max_refinements: int = 4) -> tuple[TriMesh, Deviation, float]:
    """Tessellate, and refine the meshing deflection until the measured deviation is within the
    tolerance. Returns the mesh, its deviation, and the deflection that achieved it."""
    deflection = tolerance_m
    for _ in range(max_refinements + 1):
        mesh, dev = tessellate(parts, deflection, angular_tolerance_rad)
        if dev.max_m <= tolerance_m:
            return mesh, dev, deflection
        deflection *= 0.7 * tolerance_m / dev.max_m
    raise RuntimeError(f"tessellation deviation {dev.max_m:.4g} m still exceeds the tolerance {tolerance_m} m")
