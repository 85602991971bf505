"""Sphere sets against the collision meshes of the shipped arms: the shipped descriptions, fresh fits, VAMP's.

    python -m experiments.fit_spheres [--robots panda iiwa ur5] [--out runs/fit_spheres]
                                      [--tolerances 0.01 0.02] [--samples 20000]

For each arm (:data:`ARMS`: the URDF and its shipped description ``robots/panda.yaml``,
``robots/kuka_iiwa.yaml``, ``robots/ur5.yaml``), each sphere set and each link with collision
geometry: the number of spheres; coverage, the fraction of ``--samples`` points drawn uniformly on
the link's collision surface (``trimesh.sample``) that lie inside a sphere of the link; protrusion,
how far points drawn uniformly on the boundary of the union of the link's spheres lie outside the
mesh (``trimesh.proximity.signed_distance``; 95th percentile and maximum, 0 for points inside); and
the union's volume (Monte Carlo, 200 000 points in its bounding box) against the mesh's. Totals:
coverage and protrusion pooled over links by surface area, volumes summed. Sets: ``shipped`` (the
description), ``fitted@TOL`` (``torchsgfp.robots.spheres.fit_spheres``, cached; ``--tolerances``,
none with an empty list), and for the Panda ``vamp`` (``robots/reference/vamp_panda_spheres.yaml``).
Writes ``result.json`` (per arm and set: totals, per link rows, fit time).
"""
from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

import numpy as np
import torch
import trimesh

from experiments import common  # noqa: E402

from torchsgfp.robots.description import read_yaml  # noqa: E402
from torchsgfp.robots.spheres import fit_spheres, shape_mesh  # noqa: E402
from torchsgfp.robots.urdf_model import read_urdf  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
ARMS = {"panda": "panda.yaml", "iiwa": "kuka_iiwa.yaml", "ur5": "ur5.yaml"}  # in robots/
VAMP = ROOT / "robots" / "reference" / "vamp_panda_spheres.yaml"


def union_boundary(centres: np.ndarray, radii: np.ndarray, count: int, rng) -> np.ndarray:
    """About ``count`` points uniform by area on the boundary of a union of spheres: ``(N, 3)``."""
    area = 4 * np.pi * radii**2
    per = np.maximum(1, np.round(count * area / area.sum())).astype(int)
    out = []
    for c, r, n in zip(centres, radii, per):
        d = rng.normal(size=(n, 3))
        p = c + r * d / np.linalg.norm(d, axis=1, keepdims=True)
        buried = (np.linalg.norm(p[:, None] - centres[None], axis=-1) < radii - 1e-9).any(1)
        out.append(p[~buried])
    return np.concatenate(out)


def union_volume(centres: np.ndarray, radii: np.ndarray, rng, count: int = 200_000) -> float:
    """Monte Carlo volume (m^3) of a union of spheres."""
    lo, hi = (centres - radii[:, None]).min(0), (centres + radii[:, None]).max(0)
    p = lo + (hi - lo) * rng.random((count, 3))
    inside = np.zeros(count, dtype=bool)
    for c, r in zip(centres, radii):
        inside |= np.linalg.norm(p - c, axis=1) <= r
    return float(inside.mean() * np.prod(hi - lo))


def measure(spheres: list[dict], meshes: dict[str, trimesh.Trimesh], samples: int, seed: int) -> dict:
    rng = np.random.default_rng(seed)
    rows, weights = [], []
    for link, mesh in meshes.items():
        mine = [s for s in spheres if s["link"] == link]
        row = {"link": link, "spheres": len(mine), "mesh_area_m2": float(mesh.area), "mesh_volume_m3": float(mesh.volume)}
        if mine:
            centres = np.array([s["centre"] for s in mine], dtype=float)
            radii = np.array([s["radius"] for s in mine], dtype=float)
            surface, _ = trimesh.sample.sample_surface(mesh, samples, seed=int(rng.integers(2**31)))
            inside = (np.linalg.norm(surface[:, None] - centres[None], axis=-1) <= radii).any(1)
            boundary = union_boundary(centres, radii, samples // 4, rng)
            out = np.maximum(-trimesh.proximity.signed_distance(mesh, boundary), 0)  # trimesh: + inside
            row.update(coverage=float(inside.mean()), protrusion_p95_m=float(np.percentile(out, 95)),
                       protrusion_max_m=float(out.max()), union_volume_m3=union_volume(centres, radii, rng))
        else:
            row.update(coverage=0.0, protrusion_p95_m=0.0, protrusion_max_m=0.0, union_volume_m3=0.0)
        rows.append(row)
        weights.append(mesh.area)
    w = np.array(weights) / np.sum(weights)
    total = {
        "spheres": sum(r["spheres"] for r in rows),
        "coverage": float(sum(wi * r["coverage"] for wi, r in zip(w, rows))),
        "worst_link_coverage": min(r["coverage"] for r in rows),
        "protrusion_p95_m_mean": float(sum(wi * r["protrusion_p95_m"] for wi, r in zip(w, rows))),
        "worst_link_protrusion_p95_m": max(r["protrusion_p95_m"] for r in rows),
        "protrusion_max_m": max(r["protrusion_max_m"] for r in rows),
        "union_volume_m3": sum(r["union_volume_m3"] for r in rows),
        "mesh_volume_m3": sum(r["mesh_volume_m3"] for r in rows),
    }
    return {"total": total, "links": rows}


def measure_arm(name: str, tolerances, samples: int, seed: int) -> dict:
    """Every sphere set of one arm, measured."""
    yaml = ROOT / "robots" / ARMS[name]
    desc = read_yaml(yaml)
    urdf = yaml.parent / desc["urdf"]
    model = read_urdf(urdf)
    meshes = {}
    for link, shapes in model.links.items():
        if shapes:
            meshes[link] = trimesh.util.concatenate([shape_mesh(s, urdf) for s in shapes])
    sets, fit_time = {"shipped": desc["spheres"]}, {}
    for tol in tolerances:
        start = time.perf_counter()
        fitted = fit_spheres(model, tolerance=tol)
        fit_time[f"fitted@{tol}"] = time.perf_counter() - start
        sets[f"fitted@{tol}"] = [{"link": s.link, "centre": s.centre, "radius": s.radius} for s in fitted]
    if name == "panda":
        sets["vamp"] = read_yaml(VAMP)["spheres"]
    out = {"urdf": str(urdf.relative_to(ROOT)), "description": str(yaml.relative_to(ROOT)),
           "fit_seconds": fit_time, "sets": {}}
    for key, spheres in sets.items():
        out["sets"][key] = measure(spheres, meshes, samples, seed)
        t = out["sets"][key]["total"]
        print(f"{name:>6} {key:>13}: {t['spheres']:4d} spheres, coverage {t['coverage']:.4f} (worst link "
              f"{t['worst_link_coverage']:.3f}), protrusion p95 {100 * t['worst_link_protrusion_p95_m']:.2f} cm "
              f"(worst link), max {100 * t['protrusion_max_m']:.2f} cm, union volume "
              f"{1e3 * t['union_volume_m3']:.2f} L vs mesh {1e3 * t['mesh_volume_m3']:.2f} L")
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--robots", nargs="+", choices=tuple(ARMS), default=list(ARMS))
    parser.add_argument("--out")
    parser.add_argument("--tolerances", type=float, nargs="*", default=[0.01, 0.02])
    parser.add_argument("--samples", type=int, default=20000)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--threads", type=int, default=1)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    out = common.output_dir(args.out, "fit_spheres")
    result = {"samples": args.samples, "seed": args.seed, "git": common.git_state(),
              "arms": {name: measure_arm(name, args.tolerances, args.samples, args.seed) for name in args.robots}}
    common.write_json(os.path.join(out, "result.json"), result)


if __name__ == "__main__":
    main()
