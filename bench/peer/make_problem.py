#!/usr/bin/env python3
"""Synthetic meshtwin/problem@1 documents for developing and testing the peer.

    python make_problem.py OUT.json [--nx 4] [--ny 4] [--segments 5] [--spacing 0.3]
                           [--stretch 1.03] [--curl 0.5] [--seed 0]

A flat nx x ny quad grid of vertices (z slightly perturbed), one member per grid edge laid out
as a polyline of `segments` pieces (vertex, segments - 1 interior particles, vertex), the
bottom row of vertices fixed as anchors. Goals, shaped like meshtwin's refinement problem:
a distance row per piece (rest = start length, times `stretch` along x), a bend pair per
interior joint (rest = `curl` radians per metre times the piece length along x, 0 along y),
coplanarity of each vertex with three or more members (the vertex and its members' first
interior particles), and an anchor plane for every member leaving an anchor. This is a test
problem with the real schema and structure, not a model of the T-Module.
"""

from __future__ import annotations

import argparse
import json
import os
import sys

import numpy as np

FORMAT = "meshtwin/problem@1"


def grid_problem(nx=4, ny=4, segments=5, spacing=0.3, stretch=1.03, curl=0.5, seed=0,
                 w_length=1e3, w_bend=1.0, w_lateral=5.0, w_coplanar=10.0, w_anchor=10.0,
                 jitter=1e-3) -> dict:
    """The problem document (a dict) described in the module docstring."""
    if nx < 2 or ny < 2 or segments < 1:
        raise ValueError("need nx >= 2, ny >= 2, segments >= 1")
    rng = np.random.default_rng(seed)
    nv = nx * ny

    def vid(i, j):
        return i + nx * j

    pts = [[i * spacing, j * spacing, 0.0] for j in range(ny) for i in range(nx)]
    fixed = [j == 0 for j in range(ny) for _ in range(nx)]
    faces = [[vid(i, j), vid(i + 1, j), vid(i + 1, j + 1), vid(i, j + 1)]
             for j in range(ny - 1) for i in range(nx - 1)]
    edges = [(vid(i, j), vid(i + 1, j), "x") for j in range(ny) for i in range(nx - 1)]
    edges += [(vid(i, j), vid(i, j + 1), "y") for j in range(ny - 1) for i in range(nx)]

    members = []
    for a, b, axis in edges:
        pa, pb = np.array(pts[a]), np.array(pts[b])
        chain = [a]
        for k in range(1, segments):
            pts.append(list(pa + (pb - pa) * k / segments))
            fixed.append(False)
            chain.append(len(pts) - 1)
        chain.append(b)
        # Bending-plane normal n x chord with the flat start's normal n = +z.
        normal = np.cross([0.0, 0.0, 1.0], (pb - pa) / np.linalg.norm(pb - pa))
        members.append({"particles": chain, "vertices": [a, b], "normal": normal.tolist(),
                        "_axis": axis})

    x = np.array(pts)
    x[:, 2] += jitter * rng.standard_normal(len(x)) * (~np.array(fixed))
    goals = []
    for m, mem in enumerate(members):
        ch, along_x = mem["particles"], mem["_axis"] == "x"
        for p, q in zip(ch, ch[1:]):
            length = float(np.linalg.norm(x[q] - x[p]))
            goals.append({"kind": "distance", "particles": [p, q],
                          "rest": length * (stretch if along_x else 1.0), "weight": w_length})
        piece = spacing / segments
        for p, q, r in zip(ch, ch[1:], ch[2:]):
            goals.append({"kind": "bend", "particles": [p, q, r],
                          "rest": curl * piece if along_x else 0.0, "member": m,
                          "weight": w_bend, "lateral_weight": w_lateral})
    attach: dict[int, list[int]] = {v: [] for v in range(nv)}
    for mem in members:
        ch = mem["particles"]
        attach[ch[0]].append(ch[1])
        attach[ch[-1]].append(ch[-2])
    for v in range(nv):
        if len(attach[v]) >= 3:
            goals.append({"kind": "coplanar", "particles": [v] + attach[v], "vertex": v,
                          "weight": w_coplanar})
        if fixed[v]:
            for q in attach[v]:
                if not fixed[q]:
                    goals.append({"kind": "anchor_plane", "particles": [v, q],
                                  "normal": [0.0, 0.0, 1.0], "weight": w_anchor})
    for mem in members:
        del mem["_axis"]
    return {
        "format": FORMAT,
        "particles": x.tolist(),
        "fixed": fixed,
        "vertex_count": nv,
        "faces": faces,
        "vertex_normals": [[0.0, 0.0, 1.0]] * nv,
        "members": members,
        "goals": goals,
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("out", metavar="OUT.json")
    ap.add_argument("--nx", type=int, default=4)
    ap.add_argument("--ny", type=int, default=4)
    ap.add_argument("--segments", type=int, default=5)
    ap.add_argument("--spacing", type=float, default=0.3)
    ap.add_argument("--stretch", type=float, default=1.03)
    ap.add_argument("--curl", type=float, default=0.5)
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args(argv)
    try:
        doc = grid_problem(a.nx, a.ny, a.segments, a.spacing, a.stretch, a.curl, a.seed)
    except ValueError as e:
        print(f"make_problem.py: error: {e}", file=sys.stderr)
        return 2
    tmp = a.out + ".tmp"
    with open(tmp, "w", encoding="utf-8") as f:
        json.dump(doc, f)
    os.replace(tmp, a.out)
    print(f"{a.out}: {len(doc['particles'])} particles, {len(doc['goals'])} goals")
    return 0


if __name__ == "__main__":
    sys.exit(main())
