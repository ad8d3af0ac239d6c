"""The backend-free scene model: every part of the test scene, its material and its exact shape.

One model per target build, made once by the runner (`SceneModel.from_target`) and handed to every
optical simulator. The Mitsuba scene (`render.scene.build_scene`) and lidarsim's float64 refinement
tables (`lidarsim.cast.SceneGeometry.build`) are two views of this one model, so the two cannot
disagree on the order of the shapes, on which parts are analytic spheres, or on where the ground is.

Parts are in id order; part ids index the parts table of truth/target.json (0 = nothing). The
desert floor is one more part (`ground_id = max part id + 1`), a plane at MRF y = GROUND_Y_MRF_M.
Hemispheres and light fixtures carry both representations: the analytic sphere and the CAD mesh's
triangles; which one a view uses is its `hemisphere_mode` ("analytic" | "mesh").
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from hdtsim.core.meshdata import TriMesh

# The desert floor of the track (China Lake's dry playa): Lambertian reflectance at 1064 nm ~0.2-0.3
# (dry lake-bed soils), visible albedo a light tan. It lies 1 mm below MRF y = 0 so that parts standing
# on y = 0 (vans, poles) do not share a surface with it.
GROUND_REFLECTANCE_1064 = 0.25
GROUND_ALBEDO_RGB = (0.25, 0.22, 0.18)
GROUND_Y_MRF_M = -1e-3
GROUND_HALF_SIZE_M = 2000.0
GROUND_CENTRE_Z_MRF_M = 500.0

SPHERE_KINDS = ("hemisphere", "light")  # parts that also have an analytic sphere


@dataclass(frozen=True, eq=False)
class ScenePart:
    part_id: int
    name: str
    kind: str  # van, board, hemisphere, light, pole, ... (target.json), or "ground"
    material: str
    reflectance_1064: float
    albedo_rgb: tuple[float, float, float]
    triangles: np.ndarray  # (T,) int64 indices into the model's mesh.faces (the part's CAD tessellation)
    sphere_center_mrf_m: np.ndarray | None = None  # (3,) for hemispheres and light fixtures
    sphere_radius_m: float | None = None
    radiance_w_per_m2_sr: float | None = None  # a light's emitted radiance (target.json), None otherwise

    def analytic(self, hemisphere_mode: str) -> bool:
        """Whether this part is an analytic sphere in a view of the given hemisphere_mode."""
        return hemisphere_mode == "analytic" and self.kind in SPHERE_KINDS


@dataclass(frozen=True, eq=False)
class GroundPlane:
    """The plane n . p + d = 0 with n = +y: y = y_mrf_m, a square of half size half_size_m about
    (0, y, centre_z_mrf_m)."""

    part_id: int
    y_mrf_m: float = GROUND_Y_MRF_M
    half_size_m: float = GROUND_HALF_SIZE_M
    centre_z_mrf_m: float = GROUND_CENTRE_Z_MRF_M
    reflectance_1064: float = GROUND_REFLECTANCE_1064
    albedo_rgb: tuple[float, float, float] = GROUND_ALBEDO_RGB

    @property
    def normal(self) -> np.ndarray:
        return np.array([0.0, 1.0, 0.0])

    @property
    def d_m(self) -> float:
        return -self.y_mrf_m


@dataclass(frozen=True, eq=False)
class SceneModel:
    mesh: TriMesh
    parts: tuple[ScenePart, ...]  # in part-id order
    ground: GroundPlane | None
    origin_mrf_m: np.ndarray  # (3,) default render-frame origin: the wall's near-bottom corner
    light_part_ids: np.ndarray  # (L,) int32, part id of each light in target.json's light order
    key: str = ""  # the target build's content key (for caches of views)

    @property
    def part_by_id(self) -> dict[int, ScenePart]:
        return {p.part_id: p for p in self.parts}

    def _by_part(self, attr: str) -> dict[int, str]:
        out = {p.part_id: getattr(p, attr) for p in self.parts}
        if self.ground is not None:
            out[self.ground.part_id] = "ground"
        return out

    @property
    def part_kind(self) -> dict[int, str]:
        return self._by_part("kind")

    @property
    def part_name(self) -> dict[int, str]:
        return self._by_part("name")

    @property
    def ground_id(self) -> int:
        return (max((p.part_id for p in self.parts), default=0)) + 1

    def reflectance_by_part(self) -> np.ndarray:
        """(ground_id + 1,) Lambertian reflectance at 1064 nm by part id (0: nothing)."""
        refl = np.zeros(self.ground_id + 1)
        for p in self.parts:
            refl[p.part_id] = p.reflectance_1064
        refl[self.ground_id] = self.ground.reflectance_1064 if self.ground is not None else GROUND_REFLECTANCE_1064
        return refl

    @staticmethod
    def from_target(mesh: TriMesh, target_doc: dict[str, Any], *, ground: bool = True, key: str = "") -> "SceneModel":
        """The model of a target build: truth/target.json's document (parts, materials, hemispheres,
        lights, wall) and its mesh (truth/target.ply)."""
        materials = target_doc["materials"]
        hemi = {f"hemisphere_{h['id']}": h for h in target_doc["hemispheres"]}
        light = {f"light_{lt['id']}": lt for lt in target_doc["lights"]}
        order = np.argsort(mesh.part_id, kind="stable")
        pid_sorted = mesh.part_id[order]
        parts = []
        for p in sorted(target_doc["parts"], key=lambda q: q["id"]):
            pid = int(p["id"])
            lo, hi = np.searchsorted(pid_sorted, [pid, pid + 1])
            mat = materials[p["material"]]
            centre = radius = radiance = None
            if p["kind"] == "hemisphere":
                h = hemi[p["name"]]
                centre, radius = np.asarray(h["center_mrf_m"], float), float(h["radius_m"])
            elif p["kind"] == "light":
                lt = light[p["name"]]
                centre, radius = np.asarray(lt["position_mrf_m"], float), float(lt["radius_m"])
                radiance = lt.get("radiance_w_per_m2_sr")
            parts.append(ScenePart(pid, p["name"], p["kind"], p["material"], float(mat["reflectance_1064"]),
                                   tuple(float(a) for a in mat["albedo_rgb"]), order[lo:hi], centre, radius, radiance))
        by_name = {q.name: q.part_id for q in parts}
        light_ids = np.array([by_name.get(f"light_{lt['id']}", 0) for lt in target_doc["lights"]], np.int32)
        max_id = max((q.part_id for q in parts), default=0)
        return SceneModel(mesh=mesh, parts=tuple(parts), ground=GroundPlane(max_id + 1) if ground else None,
                          origin_mrf_m=np.asarray(target_doc["wall"]["t_mrf_wall_m"], float),
                          light_part_ids=light_ids, key=key)
