"""Pure geometry of the test article: frames of the wall and boards, hemisphere placement (explicit
and seeded), and the cross-field checks of a target configuration. Arrays in, arrays out.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from hdtsim.core.config import FieldError

if TYPE_CHECKING:  # annotations only: targets/config.py imports this module to run check_target_config
    from hdtsim.targets.config import BoardConfig, HemisphereGenerator, RadiusDistribution, TargetConfig

_EPS = 1e-9


def wall_rotation_matrix(yaw_deg: float) -> np.ndarray:
    """R_mrf_wall: columns are the wall axes u, v, w in the MRF."""
    c, s = math.cos(math.radians(yaw_deg)), math.sin(math.radians(yaw_deg))
    R_yaw = np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])
    R0 = np.array([[-1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, -1.0]])
    return R_yaw @ R0


def _rot_u(angle_rad: float) -> np.ndarray:
    c, s = np.cos(angle_rad), np.sin(angle_rad)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def _rot_v(angle_rad: float) -> np.ndarray:
    c, s = np.cos(angle_rad), np.sin(angle_rad)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


@dataclass(frozen=True)
class BoardFrame:
    """p_wall = origin_wall_m + R_wall_board @ (a, b, c): (a, b) on the front face from the
    lower-left corner, c along the board normal (c = 0 front face, c = -thickness back face)."""

    R_wall_board: np.ndarray
    origin_wall_m: np.ndarray

    def to_wall(self, abc: np.ndarray) -> np.ndarray:
        return np.asarray(abc, float) @ self.R_wall_board.T + self.origin_wall_m

    @property
    def normal_wall(self) -> np.ndarray:
        return self.R_wall_board[:, 2]


def board_frame(board: BoardConfig) -> BoardFrame:
    """The board hangs flat on the face, then tilts about its own centre (about u, then v)."""
    R = _rot_u(np.radians(board.tilt_deg[0])) @ _rot_v(np.radians(board.tilt_deg[1]))
    centre = np.array([board.corner_m[0] + board.width_m / 2, board.corner_m[1] + board.height_m / 2,
                       board.standoff_m + board.thickness_m])
    origin = centre - R @ np.array([board.width_m / 2, board.height_m / 2, 0.0])
    return BoardFrame(R, origin)


def board_corners_wall(board: BoardConfig, face: str = "front") -> np.ndarray:
    """(4, 3) corners of the front (or back) face, counter-clockwise seen from the sled."""
    c = 0.0 if face == "front" else -board.thickness_m
    abc = np.array([[0, 0, c], [board.width_m, 0, c], [board.width_m, board.height_m, c], [0, board.height_m, c]])
    return board_frame(board).to_wall(abc)


def wall_to_mrf(cfg_wall, p_wall: np.ndarray) -> np.ndarray:
    R = wall_rotation_matrix(cfg_wall.yaw_deg)
    return np.asarray(p_wall, float) @ R.T + np.asarray(cfg_wall.origin_mrf_m, float)


def mrf_to_wall(cfg_wall, p_mrf: np.ndarray) -> np.ndarray:
    R = wall_rotation_matrix(cfg_wall.yaw_deg)
    return (np.asarray(p_mrf, float) - np.asarray(cfg_wall.origin_mrf_m, float)) @ R


# ----------------------------------------------------------------------------------------- layout
@dataclass(frozen=True)
class HemisphereLayout:
    """Resolved hemispheres: explicit ones first, then generated ones."""

    ids: tuple[str, ...]
    boards: tuple[str, ...]
    center_board_m: np.ndarray  # (N, 2) on the board face
    radius_m: np.ndarray  # (N,)
    materials: tuple[str, ...]
    generated: np.ndarray  # (N,) bool


def sample_radii(dist: RadiusDistribution, n: int, rng: np.random.Generator) -> np.ndarray:
    if n == 0:
        return np.zeros(0)
    if dist.kind == "uniform":
        return rng.uniform(dist.r_min_m, dist.r_max_m, n)
    if dist.kind == "choices":
        values = np.asarray(dist.values, float)
        p = None if dist.weights is None else np.asarray(dist.weights, float) / np.sum(dist.weights)
        return rng.choice(values, size=n, p=p)
    return sample_golombek_rapp_radii(dist.rock_abundance_k, dist.r_min_m, dist.r_max_m, n, rng)


def golombek_rapp_q(k: float) -> float:
    """Golombek & Rapp (1997): q(k) = 1.79 + 0.152 / k."""
    return 1.79 + 0.152 / k


def golombek_rapp_cfa(diameter_m: np.ndarray, k: float) -> np.ndarray:
    """Cumulative fractional area covered by rocks of diameter >= D: F_k(D) = k exp(-q D)."""
    return k * np.exp(-golombek_rapp_q(k) * np.asarray(diameter_m, float))


def sample_golombek_rapp_radii(k: float, r_min_m: float, r_max_m: float, n: int,
                               rng: np.random.Generator) -> np.ndarray:
    """Radii R = D/2 with D drawn from the number density implied by F_k:
    n(D) dD = -F_k'(D) dD / (pi D^2 / 4)  proportional to  exp(-q D) / D^2, on [2 r_min, 2 r_max]."""
    d_lo, d_hi = 2 * r_min_m, 2 * r_max_m
    if d_hi - d_lo < 1e-12:
        return np.full(n, r_min_m)
    q = golombek_rapp_q(k)
    grid = np.linspace(d_lo, d_hi, 4097)
    pdf = np.exp(-q * grid) / grid**2
    cdf = np.concatenate([[0.0], np.cumsum(0.5 * (pdf[1:] + pdf[:-1]) * np.diff(grid))])
    cdf /= cdf[-1]
    return 0.5 * np.interp(rng.uniform(0.0, 1.0, n), cdf, grid)


_LAYOUTS: dict[str, HemisphereLayout] = {}
_LAYOUTS_SIZE = 4


def resolve_hemispheres(cfg: TargetConfig, rng: np.random.Generator | None = None) -> HemisphereLayout:
    """Explicit hemispheres plus `generator.count` seeded ones (rng defaults to the layout seed).

    A seeded layout (generator.count > 0, the layout seed's own stream) is drawn once per process
    per target section (keyed by its content; the scenario's check, the CAD, the as-built draw and the
    as-surveyed model all resolve it): the cached layout's arrays are read-only."""
    key = None
    if rng is None and cfg.generator.count:
        key = cfg.model_dump_json()
        hit = _LAYOUTS.get(key)
        if hit is not None:
            return hit
    layout = _resolve_hemispheres(cfg, rng)
    if key is not None:
        for a in (layout.center_board_m, layout.radius_m, layout.generated):
            a.flags.writeable = False
        while len(_LAYOUTS) >= _LAYOUTS_SIZE:
            _LAYOUTS.pop(next(iter(_LAYOUTS)))
        _LAYOUTS[key] = layout
    return layout


def _resolve_hemispheres(cfg: TargetConfig, rng: np.random.Generator | None) -> HemisphereLayout:
    ids = [h.id or f"h{i:03d}" for i, h in enumerate(cfg.hemispheres)]
    boards = [h.board for h in cfg.hemispheres]
    centers = [h.center_m for h in cfg.hemispheres]
    radii = [h.radius_m for h in cfg.hemispheres]
    mats = [h.material for h in cfg.hemispheres]
    gen = cfg.generator
    n_explicit = len(ids)
    if gen.count:
        if rng is None:
            rng = np.random.Generator(np.random.PCG64(np.random.SeedSequence([gen.seed, 0x68656D69])))
        g_boards, g_centers, g_radii = _generate(cfg, gen, rng, boards, centers, radii)
        for j, (b, c, r) in enumerate(zip(g_boards, g_centers, g_radii)):
            ids.append(f"g{j:03d}")
            boards.append(b)
            centers.append(tuple(c))
            radii.append(float(r))
            mats.append("acrylic")
    return HemisphereLayout(
        ids=tuple(ids), boards=tuple(boards),
        center_board_m=np.asarray(centers, float).reshape(-1, 2),
        radius_m=np.asarray(radii, float), materials=tuple(mats),
        generated=np.arange(len(ids)) >= n_explicit,
    )


def _generate(cfg: TargetConfig, gen: HemisphereGenerator, rng: np.random.Generator,
              boards0: list[str], centers0: list, radii0: list):
    board_by_id = {b.id: b for b in cfg.boards}
    use = gen.boards or [b.id for b in cfg.boards]
    if not use:
        raise FieldError("generator.boards", "the generator needs at least one board")
    use_boards = [board_by_id[b] for b in use]
    areas = np.array([b.width_m * b.height_m for b in use_boards])
    radii = np.sort(sample_radii(gen.radius, gen.count, rng))[::-1]  # big first: they are hardest to fit
    # placed discs in wall (u, v) coordinates, flat-board approximation for spacing
    placed_uv = [np.array(board_by_id[b].corner_m) + np.asarray(c) for b, c in zip(boards0, centers0)]
    placed_r = list(radii0)
    out_b, out_c, out_r = [], [], []
    attempts, batch = 0, 512
    for r in radii:
        ok_found = False
        while attempts < gen.max_attempts:
            attempts += batch
            bi = rng.choice(len(use_boards), size=batch, p=areas / areas.sum())
            w = np.array([b.width_m for b in use_boards])[bi]
            h = np.array([b.height_m for b in use_boards])[bi]
            m = r + gen.edge_margin_m
            fits = (w > 2 * m) & (h > 2 * m)
            a = m + rng.uniform(0, 1, batch) * np.maximum(w - 2 * m, 0)
            b = m + rng.uniform(0, 1, batch) * np.maximum(h - 2 * m, 0)
            corner = np.array([b_.corner_m for b_ in use_boards])[bi]
            uv = corner + np.column_stack([a, b])
            if placed_uv:
                P = np.asarray(placed_uv)
                d = np.linalg.norm(uv[:, None, :] - P[None, :, :], axis=2)
                clear = np.all(d >= r + np.asarray(placed_r)[None, :] + gen.min_spacing_m, axis=1)
            else:
                clear = np.ones(batch, bool)
            good = np.flatnonzero(fits & clear)
            if good.size:
                k = good[0]
                out_b.append(use_boards[bi[k]].id)
                out_c.append((a[k], b[k]))
                out_r.append(r)
                placed_uv.append(uv[k])
                placed_r.append(r)
                ok_found = True
                break
        if not ok_found:
            raise FieldError("generator.count",
                             f"could place only {len(out_r)} of {gen.count} hemispheres on the boards "
                             f"within {gen.max_attempts} attempts (radius {r:.3f} m did not fit); "
                             "reduce count, radii or min_spacing_m, or add boards")
    return out_b, out_c, np.asarray(out_r)


def hemisphere_centers_wall(cfg: TargetConfig, layout: HemisphereLayout) -> tuple[np.ndarray, np.ndarray]:
    """(N, 3) centres and (N, 3) outward normals of the hemispheres in the wall frame."""
    board_by_id = {b.id: b for b in cfg.boards}
    centres = np.zeros((len(layout.ids), 3))
    normals = np.zeros((len(layout.ids), 3))
    for i, (bid, ab) in enumerate(zip(layout.boards, layout.center_board_m)):
        fr = board_frame(board_by_id[bid])
        centres[i] = fr.to_wall(np.array([ab[0], ab[1], 0.0]))
        normals[i] = fr.normal_wall
    return centres, normals


# ----------------------------------------------------------------------------------------- checks
def check_target_config(cfg: TargetConfig) -> None:
    """Cross-field checks; raises FieldError naming the offending field (relative to `target`)."""
    wall = cfg.wall
    L, H = wall.length_m, wall.height_m
    mats = set(cfg.materials)
    if wall.material not in mats:
        raise FieldError("wall.material", f"unknown material {wall.material!r}; known: {sorted(mats)}")

    # the wall must stand clear of the sled's envelope and beside the track
    foot = np.array([[0, 0, 0], [L, 0, 0], [0, 0, -wall.van.depth_m], [L, 0, -wall.van.depth_m]])
    foot_mrf = wall_to_mrf(wall, foot)
    xs = foot_mrf[:, 0]
    clearance = cfg.track.clearance_m
    if not (np.all(xs <= -clearance) or np.all(xs >= clearance)):
        raise FieldError("wall.origin_mrf_m",
                         f"the wall's footprint spans x = {xs.min():.2f}..{xs.max():.2f} m and enters the "
                         f"track envelope |x| < {clearance} m: the sled could not pass it")
    zs = foot_mrf[:, 2]
    if zs.min() < 0 or zs.max() > cfg.track.length_m:
        raise FieldError("wall.origin_mrf_m",
                         f"the wall (z = {zs.min():.1f}..{zs.max():.1f} m) must stand beside the track "
                         f"(z = 0..{cfg.track.length_m} m)")

    # boards
    for i, b in enumerate(cfg.boards):
        if b.material not in mats:
            raise FieldError(f"boards.{i}.material", f"unknown material {b.material!r}; known: {sorted(mats)}")
        u0, v0 = b.corner_m
        over = max(-u0, -v0, u0 + b.width_m - L, v0 + b.height_m - H)
        if over > _EPS:
            raise FieldError(f"boards.{i}.corner_m",
                             f"board {b.id!r} (u {u0:.3f}..{u0 + b.width_m:.3f} m, v {v0:.3f}..{v0 + b.height_m:.3f} m) "
                             f"is off the wall face (u 0..{L:.3f} m, v 0..{H:.3f} m) by {over:.3f} m")
        back = board_corners_wall(b, "back")
        if back[:, 2].min() < -_EPS:
            raise FieldError(f"boards.{i}.tilt_deg",
                             f"board {b.id!r}: the tilt pushes a corner {(-back[:, 2].min()):.3f} m into the van "
                             "face; increase standoff_m or reduce the tilt")
    rects = np.array([[b.corner_m[0], b.corner_m[1], b.corner_m[0] + b.width_m, b.corner_m[1] + b.height_m]
                      for b in cfg.boards]).reshape(-1, 4)
    if len(rects) > 1:
        ou = np.minimum(rects[:, None, 2], rects[None, :, 2]) - np.maximum(rects[:, None, 0], rects[None, :, 0])
        ov = np.minimum(rects[:, None, 3], rects[None, :, 3]) - np.maximum(rects[:, None, 1], rects[None, :, 1])
        overlap = (ou > _EPS) & (ov > _EPS)
        np.fill_diagonal(overlap, False)
        if overlap.any():
            i, j = sorted(np.argwhere(overlap)[0])
            raise FieldError(f"boards.{j}.corner_m",
                             f"board {cfg.boards[j].id!r} overlaps board {cfg.boards[i].id!r} (boards.{i})")

    # explicit hemispheres
    board_by_id = {b.id: b for b in cfg.boards}
    seen_ids: dict[str, int] = {}
    for i, h in enumerate(cfg.hemispheres):
        if h.material not in mats:
            raise FieldError(f"hemispheres.{i}.material", f"unknown material {h.material!r}; known: {sorted(mats)}")
        if h.board not in board_by_id:
            raise FieldError(f"hemispheres.{i}.board",
                             f"unknown board {h.board!r}; boards are {sorted(board_by_id) or 'none'}")
        hid = h.id or f"h{i:03d}"
        if hid in seen_ids:
            raise FieldError(f"hemispheres.{i}.id", f"duplicate hemisphere id {hid!r} (also hemispheres.{seen_ids[hid]})")
        seen_ids[hid] = i
        b = board_by_id[h.board]
        a, bb = h.center_m
        R = h.radius_m
        over = max(R - a, R - bb, a + R - b.width_m, bb + R - b.height_m)
        if over > _EPS:
            raise FieldError(f"hemispheres.{i}.center_m",
                             f"hemisphere {hid!r} (radius {R} m at {a:.3f}, {bb:.3f} m) runs {over:.3f} m off "
                             f"board {b.id!r} ({b.width_m} x {b.height_m} m)")
    if cfg.hemispheres:
        # the explicit part only (a default generator with no hemispheres, of the config's own class)
        explicit = resolve_hemispheres(cfg.model_copy(update={"generator": type(cfg.generator)(count=0)}))
        c, _ = hemisphere_centers_wall(cfg, explicit)
        d = np.linalg.norm(c[:, None, :] - c[None, :, :], axis=2)
        rsum = explicit.radius_m[:, None] + explicit.radius_m[None, :]
        bad = d < rsum - _EPS
        np.fill_diagonal(bad, False)
        if bad.any():
            i, j = sorted(np.argwhere(bad)[0])
            raise FieldError(f"hemispheres.{j}.center_m",
                             f"hemisphere {explicit.ids[j]!r} overlaps hemisphere {explicit.ids[i]!r} "
                             f"(centres {d[i, j]:.3f} m apart, radii sum {rsum[i, j]:.3f} m)")
    for k, bid in enumerate(cfg.generator.boards or []):
        if bid not in board_by_id:
            raise FieldError(f"generator.boards.{k}", f"unknown board {bid!r}; boards are {sorted(board_by_id)}")
    if cfg.generator.count:
        resolve_hemispheres(cfg)  # the seeded layout must fit: fail at load time, not at build time

    # lights
    seen_l: dict[str, int] = {}
    for i, lt in enumerate(cfg.lights):
        if lt.id in seen_l:
            raise FieldError(f"lights.{i}.id", f"duplicate light id {lt.id!r} (also lights.{seen_l[lt.id]})")
        seen_l[lt.id] = i
        u, v, w = lt.position_m
        if w < 0:
            raise FieldError(f"lights.{i}.position_m",
                             f"light {lt.id!r} is behind the wall face (w = {w} m < 0); lights stand on or in "
                             "front of the target")
        if w < lt.radius_m:
            raise FieldError(f"lights.{i}.position_m",
                             f"light {lt.id!r}: its fixture (radius {lt.radius_m} m) would cut the face "
                             f"(w = {w} m); mount it at w >= radius")
        if v < lt.radius_m:
            raise FieldError(f"lights.{i}.position_m", f"light {lt.id!r} is below the ground (v = {v} m)")
        p = wall_to_mrf(wall, np.array([u, v, w]))
        if abs(p[0]) < clearance:
            raise FieldError(f"lights.{i}.position_m",
                             f"light {lt.id!r} at x = {p[0]:.2f} m stands in the track envelope |x| < {clearance} m")

    # the LDM: behind the target, beside the track, looking down it
    ldm = np.asarray(cfg.ldm.range_centre_mrf_m, float)
    if mrf_to_wall(wall, ldm)[2] >= 0:
        raise FieldError("ldm.range_centre_mrf_m",
                         "the LDM must stand behind the target (beyond the wall face along the track)")
    if abs(ldm[0]) < clearance:
        raise FieldError("ldm.range_centre_mrf_m",
                         f"the LDM at x = {ldm[0]} m stands in the track envelope |x| < {clearance} m")
    if not (0 <= ldm[2] <= cfg.track.length_m):
        raise FieldError("ldm.range_centre_mrf_m", f"z = {ldm[2]} m is off the track (0..{cfg.track.length_m} m)")
