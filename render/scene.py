"""One Mitsuba scene for every optical sensor, assembled from the target's files.

Every target part becomes one Mitsuba shape, so `shape_index` of a (preliminary) intersection
maps to the part through `SceneBundle.shape_part_id` (scene.shapes() order). Hemispheres and light
fixtures can be traced as analytic spheres (mode "analytic": the half of a hemisphere's sphere
behind the board face is hidden inside the board and van) or as the CadQuery mesh ("mesh").

Dr.Jit's LLVM variant works in float32: the scene lives in a render frame shifted from the MRF,
p_render = p_mrf - origin_mrf_m (default: the wall's near-bottom corner), which keeps coordinates
small near the target.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

from hdtsim.render.variant import mitsuba
from hdtsim.targets.meshdata import TriMesh

GROUND_REFLECTANCE_1064 = 0.25  # dry desert playa at 1 um (China Lake), ~0.2-0.3
GROUND_ALBEDO_RGB = (0.25, 0.22, 0.18)


@dataclass(frozen=True)
class SceneBundle:
    scene: Any  # mitsuba Scene
    origin_mrf_m: np.ndarray  # (3,) p_render = p_mrf - origin_mrf_m
    shape_part_id: np.ndarray  # (n_shapes,) int32: part id of scene.shapes()[k]
    part_kind: dict[int, str]
    part_name: dict[int, str]
    reflectance_1064: np.ndarray  # (max_part_id + 1,) Lambertian reflectance by part id (0: nothing)
    hemisphere_mode: str
    light_part_ids: np.ndarray  # part ids of light fixtures, in target.json light order
    extra: dict = field(default_factory=dict)

    def part_of_shape_index(self, shape_index: np.ndarray) -> np.ndarray:
        """Part id for each shape_index (0 for a miss: shape_index out of range)."""
        idx = np.asarray(shape_index, dtype=np.int64)
        out = np.zeros(idx.shape, np.int32)
        ok = (idx >= 0) & (idx < len(self.shape_part_id))
        out[ok] = self.shape_part_id[idx[ok]]
        return out


def _mi_mesh(mi, name: str, vertices: np.ndarray, faces: np.ndarray):
    m = mi.Mesh(name, len(vertices), len(faces), has_vertex_normals=False)
    params = mi.traverse(m)
    # flat buffers, in the buffer type the variant uses (works for scalar and vectorised variants)
    vp, fc = params["vertex_positions"], params["faces"]
    params["vertex_positions"] = type(vp)(np.ascontiguousarray(vertices, dtype=np.float32).ravel())
    params["faces"] = type(fc)(np.ascontiguousarray(faces, dtype=np.uint32).ravel())
    params.update()
    return m


def build_scene(mesh: TriMesh, target_doc: dict[str, Any], *,
                hemisphere_mode: Literal["analytic", "mesh"] = "analytic",
                lights_emit: bool = False, light_radiance_scale: float = 1.0,
                ground: bool = True, ground_half_size_m: float = 2000.0,
                albedo_scale: float = 1.0, origin_mrf_m: np.ndarray | None = None,
                extra_objects: dict[str, Any] | None = None) -> SceneBundle:
    """Assemble the scene. `lights_emit` makes the light fixtures area emitters (for the camera)
    with the radiance of target.json's lights (times `light_radiance_scale`); `albedo_scale` dims the
    visible-band albedo of every surface, the ground included (0: a night scene that reflects nothing); `extra_objects` are added as they are (sensors, emitters)."""
    mi = mitsuba()
    origin = np.asarray(origin_mrf_m if origin_mrf_m is not None else target_doc["wall"]["t_mrf_wall_m"], float)
    parts = {p["id"]: p for p in target_doc["parts"]}
    materials = target_doc["materials"]
    max_id = max(parts) if parts else 0
    ground_id = max_id + 1
    refl = np.zeros(ground_id + 1)
    for pid, p in parts.items():
        refl[pid] = materials[p["material"]]["reflectance_1064"]
    refl[ground_id] = GROUND_REFLECTANCE_1064

    light_ids_in_order = [lt["id"] for lt in target_doc["lights"]]
    light_by_name = {f"light_{lt['id']}": lt for lt in target_doc["lights"]}
    hemi_by_name = {f"hemisphere_{h['id']}": h for h in target_doc["hemispheres"]}
    radiance_by_light = {lt["id"]: lt.get("radiance_w_per_m2_sr") for lt in target_doc["lights"]}

    order = np.argsort(mesh.part_id, kind="stable")
    pid_sorted = mesh.part_id[order]
    bounds = np.searchsorted(pid_sorted, np.arange(max_id + 2))

    def bsdf(material: str):
        a = np.clip(np.asarray(materials[material]["albedo_rgb"], float) * albedo_scale, 0, 1)
        return {"type": "diffuse", "reflectance": {"type": "rgb", "value": a.tolist()}}

    objects: dict[str, Any] = {"type": "scene"}
    light_part_ids = np.zeros(len(light_ids_in_order), np.int32)
    for pid in sorted(parts):
        p = parts[pid]
        key = f"part_{pid:05d}"
        analytic = hemisphere_mode == "analytic" and p["kind"] in ("hemisphere", "light")
        if p["kind"] == "light":
            lt = light_by_name[p["name"]]
            light_part_ids[light_ids_in_order.index(lt["id"])] = pid
        if analytic:
            if p["kind"] == "hemisphere":
                h = hemi_by_name[p["name"]]
                centre, radius = np.asarray(h["center_mrf_m"]), h["radius_m"]
            else:
                centre, radius = np.asarray(lt["position_mrf_m"]), lt["radius_m"]
            obj: dict[str, Any] = {"type": "sphere", "center": (centre - origin).tolist(), "radius": float(radius),
                                   "bsdf": bsdf(p["material"])}
        else:
            tri = order[bounds[pid]:bounds[pid + 1]]
            if len(tri) == 0:
                continue
            f = mesh.faces[tri]
            used, inv = np.unique(f.ravel(), return_inverse=True)
            m = _mi_mesh(mi, key, mesh.vertices_m[used] - origin, inv.reshape(-1, 3))
            m.set_bsdf(mi.load_dict(bsdf(p["material"])))
            obj = m
        if p["kind"] == "light" and lights_emit:
            rad = radiance_by_light.get(lt["id"]) or 1.0
            emit = {"type": "area", "radiance": {"type": "rgb", "value": [rad * light_radiance_scale] * 3}}
            if isinstance(obj, dict):
                obj["emitter"] = emit
            else:
                raise ValueError("light emitters need hemisphere_mode='analytic' (lights as analytic spheres)")
        objects[key] = obj
    if ground:
        g = ground_half_size_m
        # a square of the desert floor at y = 0, centred on the wall, facing up
        objects[f"part_{ground_id:05d}"] = {
            "type": "rectangle",
            "to_world": mi.ScalarTransform4f().translate([0.0 - origin[0], -origin[1] - 1e-3, 500.0 - origin[2]])
            @ mi.ScalarTransform4f().rotate([1, 0, 0], -90) @ mi.ScalarTransform4f().scale([g, g, 1]),
            "bsdf": {"type": "diffuse", "reflectance": {"type": "rgb", "value": np.clip(
                np.asarray(GROUND_ALBEDO_RGB) * albedo_scale, 0, 1).tolist()}},
        }
    if extra_objects:
        objects.update(extra_objects)
    scene = mi.load_dict(objects)
    shape_part = []
    for s in scene.shapes():
        sid = s.id()
        shape_part.append(int(sid.split("_")[1]) if sid.startswith("part_") else 0)
    kinds = {pid: p["kind"] for pid, p in parts.items()}
    names = {pid: p["name"] for pid, p in parts.items()}
    if ground:
        kinds[ground_id] = "ground"
        names[ground_id] = "ground"
    return SceneBundle(scene=scene, origin_mrf_m=origin, shape_part_id=np.asarray(shape_part, np.int32),
                       part_kind=kinds, part_name=names, reflectance_1064=refl, hemisphere_mode=hemisphere_mode,
                       light_part_ids=light_part_ids)
