#!/usr/bin/env python3
"""The general-purpose peer for meshtwin's benchmark: scipy.optimize.least_squares.

Solves a meshtwin reconstruction problem (``meshtwin/problem@1``, see README.md) by minimising
``E = sum 1/2 w_k r_k^2`` over the free particle positions with scipy's trust-region reflective
method, a finite-difference Jacobian over a declared sparsity pattern (``jac_sparsity=``) and
the LSMR trust-region solver, which is what a user reaches for with a sparse problem.

    python least_squares.py PROBLEM.json OUT.json [--budgets 1,2,5,10,20,50,100]
                            [--method trf] [--ftol 1e-8] [--xtol 1e-8] [--gtol 1e-8]
                            [--x-scale 1|jac]

Each budget is a separate solve from the start positions with ``max_nfev = budget``, plus one
solve with scipy's default budget (``"budget": null``). Writes ``meshtwin/peer-result@1`` to
OUT.json atomically. Exit codes: 0 done (a run that failed is reported in OUT.json), 1 the
output could not be written, 2 bad arguments or a malformed PROBLEM.json.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import sys
import tempfile
import time

# One core, as meshtwin's own targets are stated: OpenBLAS's threaded level-1 kernels (LSMR's
# dot products and norms) were measured 200x slower than one thread on this project's loaded
# 2-core machine. Set before numpy loads; an explicit setting in the environment wins.
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import numpy as np  # noqa: E402
import scipy  # noqa: E402
import scipy.sparse as sp  # noqa: E402
from scipy.optimize import least_squares  # noqa: E402

PROBLEM_FORMAT = "meshtwin/problem@1"
RESULT_FORMAT = "meshtwin/peer-result@1"
DEFAULT_BUDGETS = (1, 2, 5, 10, 20, 50, 100)
# A non-finite residual is replaced by this (before weighting), as meshtwin's evaluation does.
NONFINITE_RESIDUAL = 1e6
BUDGET_MEANING = (
    "max_nfev of scipy.optimize.least_squares: residual evaluations at trial points "
    "(the start included), not counting the evaluations of the finite-difference Jacobian; "
    "residual_calls counts every evaluation, the Jacobian's included"
)


class ProblemError(ValueError):
    """A malformed problem document; the message names the field."""


# --------------------------------------------------------------------------------------------
# Reading and checking the problem document


def _is_number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _number(v, where: str, *, nonneg: bool = False) -> float:
    if not _is_number(v) or not math.isfinite(v):
        raise ProblemError(f"{where}: expected a finite number, got {v!r}")
    if nonneg and v < 0:
        raise ProblemError(f"{where}: expected a number >= 0, got {v!r}")
    return float(v)


def _vec3(v, where: str) -> list[float]:
    if not isinstance(v, list) or len(v) != 3:
        raise ProblemError(f"{where}: expected [x, y, z], got {v!r}")
    return [_number(c, f"{where}[{i}]") for i, c in enumerate(v)]


def _index(v, where: str, bound: int, what: str) -> int:
    if not isinstance(v, int) or isinstance(v, bool):
        raise ProblemError(f"{where}: expected an integer {what} index, got {v!r}")
    if not 0 <= v < bound:
        raise ProblemError(f"{where}: {what} index {v} out of range (0..{bound - 1})")
    return v


def _list(doc, key: str, where: str = "") -> list:
    name = f"{where}{key}"
    if key not in doc:
        raise ProblemError(f"{name}: missing")
    v = doc[key]
    if not isinstance(v, list):
        raise ProblemError(f"{name}: expected a list, got {type(v).__name__}")
    return v


def _indices(doc, key: str, where: str, bound: int, what: str, count=None, least=None,
             name=None) -> list[int]:
    v = _list(doc, key, where)
    name = name or f"{where}{key}"
    if count is not None and len(v) != count:
        raise ProblemError(f"{name}: expected {count} {what} indices, got {len(v)}")
    if least is not None and len(v) < least:
        raise ProblemError(f"{name}: expected at least {least} {what} indices, got {len(v)}")
    return [_index(p, f"{name}[{i}]", bound, what) for i, p in enumerate(v)]


def _field(doc, key: str, where: str):
    if key not in doc:
        raise ProblemError(f"{where}{key}: missing")
    return doc[key]


def load_problem(path: str) -> "Problem":
    """Reads and checks PROBLEM.json; every error is a ProblemError naming the file and field."""
    try:
        with open(path, encoding="utf-8") as f:
            text = f.read()
    except OSError as e:
        raise ProblemError(f"{path}: cannot read: {e.strerror}") from None
    except UnicodeDecodeError as e:
        raise ProblemError(f"{path}: not UTF-8 text: {e}") from None

    def no_constant(name):
        raise ProblemError(f"{path}: {name} is not a number JSON allows")

    try:
        doc = json.loads(text, parse_constant=no_constant)
    except json.JSONDecodeError as e:
        raise ProblemError(f"{path}: not JSON: {e.msg} at line {e.lineno} column {e.colno}") from None
    except ProblemError:
        raise
    except RecursionError:
        raise ProblemError(f"{path}: not JSON: nested too deeply") from None
    try:
        return Problem(doc)
    except ProblemError as e:
        raise ProblemError(f"{path}: {e}") from None


# --------------------------------------------------------------------------------------------
# The problem: residuals and sparsity


class Problem:
    """A checked problem with vectorised residuals over the free coordinates.

    Row order: distance rows, then bend rows (in-plane, lateral for each bend goal), then
    turning rows, then coplanar rows (grouped by the goal's particle count), then anchor-plane rows.
    """

    def __init__(self, doc):
        if not isinstance(doc, dict):
            raise ProblemError("expected a JSON object at the top level")
        fmt = _field(doc, "format", "")
        if fmt != PROBLEM_FORMAT:
            raise ProblemError(f"format: expected {PROBLEM_FORMAT!r}, got {fmt!r}")

        parts = _list(doc, "particles")
        if not parts:
            raise ProblemError("particles: empty")
        self.x0 = np.array([_vec3(p, f"particles[{i}]") for i, p in enumerate(parts)], float)
        n_part = len(parts)

        fixed = _list(doc, "fixed")
        if len(fixed) != n_part:
            raise ProblemError(f"fixed: expected {n_part} entries (one per particle), got {len(fixed)}")
        for i, f in enumerate(fixed):
            if not isinstance(f, bool):
                raise ProblemError(f"fixed[{i}]: expected true or false, got {f!r}")
        self.fixed = np.array(fixed, bool)

        nv = _field(doc, "vertex_count", "")
        if not isinstance(nv, int) or isinstance(nv, bool) or not 0 <= nv <= n_part:
            raise ProblemError(f"vertex_count: expected an integer in 0..{n_part}, got {nv!r}")
        self.vertex_count = nv

        faces = _list(doc, "faces")
        face_rows = []
        for i, f in enumerate(faces):
            if not isinstance(f, list):
                raise ProblemError(f"faces[{i}]: expected [a, b, c, d], got {f!r}")
            face_rows.append(_indices({"f": f}, "f", "", nv, "vertex", count=4, name=f"faces[{i}]"))
        self.faces = np.array(face_rows, np.int64).reshape(-1, 4)

        normals = _list(doc, "vertex_normals")
        if len(normals) != nv:
            raise ProblemError(f"vertex_normals: expected {nv} entries (one per vertex), got {len(normals)}")
        self.vn0 = np.array([_vec3(n, f"vertex_normals[{i}]") for i, n in enumerate(normals)], float).reshape(-1, 3)

        members = _list(doc, "members")
        m_first, m_last, m_va, m_vb, m_n0, m_parts = [], [], [], [], [], []
        for i, m in enumerate(members):
            w = f"members[{i}]."
            if not isinstance(m, dict):
                raise ProblemError(f"members[{i}]: expected an object")
            ps = _indices(m, "particles", w, n_part, "particle", least=2)
            va, vb = _indices(m, "vertices", w, nv, "vertex", count=2)
            m_first.append(ps[0])
            m_last.append(ps[-1])
            m_va.append(va)
            m_vb.append(vb)
            m_n0.append(_vec3(_field(m, "normal", w), f"{w}normal"))
            m_parts.append(ps)
        self.m_first = np.array(m_first, np.int64)
        self.m_last = np.array(m_last, np.int64)
        self.m_va = np.array(m_va, np.int64)
        self.m_vb = np.array(m_vb, np.int64)
        self.m_n0 = np.array(m_n0, float).reshape(-1, 3)
        n_mem = len(members)

        goals = _list(doc, "goals")
        dist, bend, turn, cop, anch = [], [], [], [], []
        for i, g in enumerate(goals):
            w = f"goals[{i}]."
            if not isinstance(g, dict):
                raise ProblemError(f"goals[{i}]: expected an object")
            kind = _field(g, "kind", w)
            if kind == "distance":
                a, b = _indices(g, "particles", w, n_part, "particle", count=2)
                dist.append((a, b, _number(_field(g, "rest", w), f"{w}rest"),
                             _number(_field(g, "weight", w), f"{w}weight", nonneg=True)))
            elif kind == "bend":
                a, b, c = _indices(g, "particles", w, n_part, "particle", count=3)
                mem = _field(g, "member", w)
                mem = _index(mem, f"{w}member", n_mem, "member")
                bend.append((a, b, c, mem, _number(_field(g, "rest", w), f"{w}rest"),
                             _number(_field(g, "weight", w), f"{w}weight", nonneg=True),
                             _number(_field(g, "lateral_weight", w), f"{w}lateral_weight", nonneg=True)))
            elif kind == "turning":
                ps = _indices(g, "particles", w, n_part, "particle", count=4)
                mem = _index(_field(g, "member", w), f"{w}member", n_mem, "member")
                delta = _number(_field(g, "delta", w), f"{w}delta", nonneg=True)
                if not delta > 0:
                    raise ProblemError(f"{w}delta: expected a number > 0, got {delta!r}")
                turn.append((*ps, mem, _number(_field(g, "rest", w), f"{w}rest"), delta,
                             _number(_field(g, "weight", w), f"{w}weight", nonneg=True)))
            elif kind == "coplanar":
                ps = _indices(g, "particles", w, n_part, "particle", least=3)
                v = _index(_field(g, "vertex", w), f"{w}vertex", nv, "vertex")
                cop.append((ps, v, _number(_field(g, "weight", w), f"{w}weight", nonneg=True)))
            elif kind == "anchor_plane":
                a, b = _indices(g, "particles", w, n_part, "particle", count=2)
                anch.append((a, b, _vec3(_field(g, "normal", w), f"{w}normal"),
                             _number(_field(g, "weight", w), f"{w}weight", nonneg=True)))
            else:
                raise ProblemError(
                    f"{w}kind: expected one of distance, bend, turning, coplanar, anchor_plane, got {kind!r}")

        # Free coordinates.
        self.free = np.flatnonzero(~self.fixed)
        self.col_of = np.full(n_part, -1, np.int64)
        self.col_of[self.free] = np.arange(len(self.free))
        self.n_unknowns = 3 * len(self.free)

        # Vertex-face incidence (each face once per vertex), for vertex normals.
        nf = len(self.faces)
        inc = {(int(v), f) for f in range(nf) for v in self.faces[f]}
        vi = np.array([v for v, _ in inc], np.int64)
        fi = np.array([f for _, f in inc], np.int64)
        self.vertex_faces = sp.csr_matrix((np.ones(len(inc)), (vi, fi)), shape=(nv, nf))

        # Start lateral axis of each member (fallback when the chord vanishes).
        c0 = self.x0[self.m_last] - self.x0[self.m_first]
        lc0 = np.linalg.norm(c0, axis=1)
        self.m_l0 = np.zeros_like(self.m_n0)
        ok = lc0 > 0
        self.m_l0[ok] = np.cross(c0[ok] / lc0[ok, None], self.m_n0[ok])

        # Goals as arrays.
        d = np.array(dist, float).reshape(-1, 4)
        self.d_a, self.d_b = d[:, 0].astype(np.int64), d[:, 1].astype(np.int64)
        self.d_rest = d[:, 2]
        b = np.array(bend, float).reshape(-1, 7)
        self.b_a, self.b_b, self.b_c = (b[:, k].astype(np.int64) for k in range(3))
        self.b_m = b[:, 3].astype(np.int64)
        self.b_rest = b[:, 4]
        t = np.array(turn, float).reshape(-1, 8)
        self.t_p = t[:, 0:4].astype(np.int64)
        self.t_m = t[:, 4].astype(np.int64)
        self.t_rest = t[:, 5]
        self.t_delta = t[:, 6]
        a = np.array([(p, q, *n, wt) for p, q, n, wt in anch], float).reshape(-1, 6)
        self.a_a, self.a_b = a[:, 0].astype(np.int64), a[:, 1].astype(np.int64)
        self.a_n = a[:, 2:5]
        # Coplanar goals grouped by size, keeping goal order within a group.
        by_size: dict[int, list[int]] = {}
        for k, (ps, _, _) in enumerate(cop):
            by_size.setdefault(len(ps), []).append(k)
        self.c_groups = []  # (particles (G, k), vertex (G,))
        c_weights, c_rows = [], []
        for size in sorted(by_size):
            ks = by_size[size]
            self.c_groups.append((np.array([cop[k][0] for k in ks], np.int64),
                                  np.array([cop[k][1] for k in ks], np.int64)))
            c_weights.extend(np.repeat([cop[k][2] for k in ks], size))
            c_rows.extend(cop[k][0] for k in ks for _ in range(size))

        weights = np.concatenate([
            d[:, 3],
            np.stack([b[:, 5], b[:, 6]], axis=1).ravel(),
            t[:, 7],
            np.array(c_weights, float),
            a[:, 5],
        ])
        self.sqrt_w = np.sqrt(weights)
        self.n_rows = len(weights)

        # Particles each row depends on, in row order (for the sparsity pattern).
        member_frame = []
        vf = self.vertex_faces.tocsr()
        for k in range(n_mem):
            deps = {int(self.m_first[k]), int(self.m_last[k])}
            for v in (self.m_va[k], self.m_vb[k]):
                for f in vf.indices[vf.indptr[v]:vf.indptr[v + 1]]:
                    deps.update(int(q) for q in self.faces[f])
            member_frame.append(sorted(deps))
        self._row_deps = (
            [[int(p), int(q)] for p, q in zip(self.d_a, self.d_b)]
            + [dep for (p, q, r, mem, *_ ) in bend
               for dep in ([p, q, r] + member_frame[mem],) * 2]
            + [[int(q) for q in ps] + member_frame[int(mem)] for ps, mem in zip(self.t_p, self.t_m)]
            + list(c_rows)
            + [[int(p), int(q)] for p, q in zip(self.a_a, self.a_b)]
        )
        self.counts = {"distance": len(dist), "bend": len(bend), "turning": len(turn),
                       "coplanar": len(cop),
                       "anchor_plane": len(anch)}

    # ----------------------------------------------------------------------------------------

    def positions(self, z: np.ndarray) -> np.ndarray:
        """All particle positions (P, 3) for the free coordinates z."""
        x = self.x0.copy()
        x[self.free] = np.asarray(z, float).reshape(-1, 3)
        return x

    def start(self) -> np.ndarray:
        """The free coordinates at the start."""
        return self.x0[self.free].ravel().copy()

    def vertex_normals(self, x: np.ndarray) -> np.ndarray:
        """Vertex normals at positions x: mean of the incident faces' unit diagonal crosses,
        or the start normal where that sum has norm <= 1e-9."""
        nv = self.vertex_count
        if len(self.faces):
            f = self.faces
            cr = np.cross(x[f[:, 2]] - x[f[:, 0]], x[f[:, 3]] - x[f[:, 1]])
            ln = np.linalg.norm(cr, axis=1)
            unit = np.divide(cr, ln[:, None], out=np.zeros_like(cr), where=ln[:, None] > 0)
            n = self.vertex_faces @ unit
        else:
            n = np.zeros((nv, 3))
        ln = np.linalg.norm(n, axis=1)
        ok = ln > 1e-9
        out = self.vn0.copy()
        out[ok] = n[ok] / ln[ok, None]
        return out

    def member_frames(self, x: np.ndarray, vn: np.ndarray):
        """Bending-plane normal and lateral axis of each member at positions x."""
        c = x[self.m_last] - x[self.m_first]
        s = vn[self.m_va] + vn[self.m_vb]
        axis = np.cross(s, c)
        la = np.linalg.norm(axis, axis=1)
        lc = np.linalg.norm(c, axis=1)
        ls = np.linalg.norm(s, axis=1)
        ok = (la >= 1e-9 * lc) & (ls >= 1e-9) & (la > 0)
        m = self.m_n0.copy()
        m[ok] = axis[ok] / la[ok, None]
        lat = self.m_l0.copy()
        okc = lc > 0
        lat[okc] = np.cross(c[okc] / lc[okc, None], m[okc])
        return m, lat

    def raw_residuals(self, x: np.ndarray) -> np.ndarray:
        """Unweighted residuals r_k at positions x (P, 3), in row order."""
        vn = self.vertex_normals(x)
        out = []
        # distance
        d = x[self.d_b] - x[self.d_a]
        out.append(np.linalg.norm(d, axis=1) - self.d_rest)
        m, lat = self.member_frames(x, vn) if len(self.b_a) or len(self.t_m) else (None, None)
        # bend
        if len(self.b_a):
            e1 = x[self.b_b] - x[self.b_a]
            e2 = x[self.b_c] - x[self.b_b]
            cr = np.cross(e1, e2)
            cdot = np.einsum("ij,ij->i", e1, e2)
            s_in = np.einsum("ij,ij->i", m[self.b_m], cr)
            s_lat = np.einsum("ij,ij->i", lat[self.b_m], cr)
            # Lateral: the tilt out of the bending plane against the whole in-plane part of
            # the turn, as the library measures it.
            h = np.hypot(cdot, s_in)
            r_in = np.arctan2(s_in, cdot) - self.b_rest
            r_lat = np.arctan2(s_lat, h)
            r_in[s_in * s_in + cdot * cdot < 1e-30] = 0.0
            r_lat[s_lat * s_lat + h * h < 1e-30] = 0.0
            out.append(np.stack([r_in, r_lat], axis=1).ravel())
        # turning: pseudo-Huber transform of the clamp-to-clamp turning
        if len(self.t_m):
            p = self.t_p
            e1 = x[p[:, 1]] - x[p[:, 0]]
            e2 = x[p[:, 3]] - x[p[:, 2]]
            cr = np.cross(e1, e2)
            cdot = np.einsum("ij,ij->i", e1, e2)
            s_in = np.einsum("ij,ij->i", m[self.t_m], cr)
            t = np.arctan2(s_in, cdot) - self.t_rest
            s = np.sqrt(1.0 + (t / self.t_delta) ** 2)
            r_t = t * np.sqrt(2.0 / (s + 1.0))
            r_t[s_in * s_in + cdot * cdot < 1e-30] = 0.0
            out.append(r_t)
        # coplanar
        for parts, vert in self.c_groups:
            p = x[parts]  # (G, k, 3)
            dev = p - p.mean(axis=1, keepdims=True)
            scatter = np.einsum("gki,gkj->gij", dev, dev)
            with np.errstate(invalid="ignore"):
                _, vecs = np.linalg.eigh(scatter)
            n = vecs[:, :, 0]
            bad = ~np.all(np.isfinite(n), axis=1)
            n[bad] = vn[vert[bad]]
            flip = np.einsum("ij,ij->i", n, vn[vert]) < 0
            n[flip] = -n[flip]
            out.append(np.einsum("gki,gi->gk", dev, n).ravel())
        # anchor plane
        out.append(np.einsum("ij,ij->i", self.a_n, x[self.a_b] - x[self.a_a]))
        r = np.concatenate(out)
        r[~np.isfinite(r)] = NONFINITE_RESIDUAL
        return r

    def residuals(self, z: np.ndarray) -> np.ndarray:
        """Weighted residuals sqrt(w_k) r_k over the free coordinates z (least_squares' fun)."""
        return self.sqrt_w * self.raw_residuals(self.positions(z))

    def energy(self, z: np.ndarray) -> float:
        """E = sum 1/2 w_k r_k^2 at the free coordinates z."""
        f = self.residuals(z)
        return 0.5 * float(f @ f)

    def sparsity(self) -> sp.csr_matrix:
        """Rows x free coordinates: 1 where a row may depend on the coordinate."""
        rows, parts = [], []
        for k, deps in enumerate(self._row_deps):
            rows.extend([k] * len(deps))
            parts.extend(deps)
        rows = np.array(rows, np.int64)
        cols = self.col_of[np.array(parts, np.int64)]
        keep = cols >= 0
        rows, cols = rows[keep], cols[keep]
        rows = np.repeat(rows, 3)
        cols = (3 * cols[:, None] + np.arange(3)).ravel()
        s = sp.csr_matrix((np.ones(len(rows)), (rows, cols)), shape=(self.n_rows, self.n_unknowns))
        s.sum_duplicates()
        s.data[:] = 1.0
        return s


# --------------------------------------------------------------------------------------------
# Solving


def _finite(v) -> bool:
    return v is not None and bool(np.all(np.isfinite(v)))


def solve(problem: Problem, budgets, method="trf", ftol=1e-8, xtol=1e-8, gtol=1e-8,
          x_scale=None, time_limit=None) -> dict:
    """Solves from the start once per budget (max_nfev) and once with scipy's default budget;
    returns the result document (no NaN or infinity in it). With `time_limit` (seconds), a
    run still going after that long is stopped at the end of an iteration (status -2)."""
    z0 = problem.start()
    pattern = problem.sparsity()
    calls = [0]

    def fun(z):
        calls[0] += 1
        return problem.residuals(z)

    start_cost = problem.energy(z0)
    runs = []
    clock = [0.0]

    def callback(x):  # noqa: ARG001 - scipy picks the signature by its parameter name
        if time.perf_counter() - clock[0] > time_limit:
            raise StopIteration
    for budget in list(budgets) + [None]:
        calls[0] = 0
        run = {"budget": budget}
        try:
            if problem.n_unknowns == 0:
                raise ValueError("no free particle: nothing to solve")
            kwargs = dict(jac="2-point", jac_sparsity=pattern, method=method, tr_solver="lsmr",
                          ftol=ftol, xtol=xtol, gtol=gtol, max_nfev=budget)
            if x_scale is not None:
                kwargs["x_scale"] = x_scale
            if time_limit is not None:
                kwargs["callback"] = callback
            t0 = clock[0] = time.perf_counter()
            res = least_squares(fun, z0, **kwargs)
            seconds = time.perf_counter() - t0
            verts = problem.positions(res.x)[: problem.vertex_count]
            cost, opt = float(res.cost), float(res.optimality)
            if not (_finite(cost) and _finite(opt) and _finite(verts) and math.isfinite(seconds)):
                raise FloatingPointError("least_squares returned a non-finite result")
            run.update(ok=True, seconds=seconds, nfev=int(res.nfev),
                       njev=None if res.njev is None else int(res.njev),
                       residual_calls=calls[0], status=int(res.status), message=str(res.message),
                       success=bool(res.success), cost=cost, optimality=opt,
                       vertices=verts.tolist())
        except Exception as e:  # a failed run is reported, never written as NaN
            run.update(ok=False, seconds=None, nfev=None, njev=None, residual_calls=calls[0],
                       status=None, message=f"failed: {type(e).__name__}: {e}", success=False,
                       cost=None, optimality=None, vertices=None)
        runs.append(run)

    return {
        "format": RESULT_FORMAT,
        "scipy": scipy.__version__,
        "numpy": np.__version__,
        "python": platform.python_version(),
        "blas_threads": os.environ.get("OPENBLAS_NUM_THREADS"),
        "method": method,
        "tr_solver": "lsmr",
        "jac": "2-point",
        "ftol": ftol,
        "xtol": xtol,
        "gtol": gtol,
        "x_scale": 1.0 if x_scale is None else x_scale,
        "time_limit": time_limit,
        "budget_counts": BUDGET_MEANING,
        "problem": {
            "particles": int(len(problem.x0)),
            "free_particles": int(len(problem.free)),
            "unknowns": int(problem.n_unknowns),
            "rows": int(problem.n_rows),
            "goals": problem.counts,
            "jacobian_pattern_nonzeros": int(pattern.nnz),
            "start_cost": start_cost if math.isfinite(start_cost) else None,
        },
        "runs": runs,
    }


def write_atomic(path: str, doc: dict) -> None:
    """Writes JSON to path through a temporary file in the same folder and a rename."""
    text = json.dumps(doc, allow_nan=False, separators=(",", ":"))
    folder = os.path.dirname(os.path.abspath(path))
    fd, tmp = tempfile.mkstemp(prefix=".peer-", suffix=".tmp", dir=folder)
    try:
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)  # as an ordinary file would be, not mkstemp's 0600
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            f.write(text)
            f.write("\n")
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise


# --------------------------------------------------------------------------------------------
# Command line


class _Parser(argparse.ArgumentParser):
    def error(self, message):
        self.print_usage(sys.stderr)
        print(f"least_squares.py: error: {message}", file=sys.stderr)
        sys.exit(2)


def _budgets(text: str):
    out = []
    for part in text.split(","):
        part = part.strip()
        try:
            b = int(part)
        except ValueError:
            raise argparse.ArgumentTypeError(f"budget {part!r} is not an integer") from None
        if b < 1:
            raise argparse.ArgumentTypeError(f"budget {b} must be at least 1")
        out.append(b)
    return out


def _tol(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not math.isfinite(v) or v < 0:
        raise argparse.ArgumentTypeError(f"{text!r} must be a finite number >= 0")
    return v


def _x_scale(text: str):
    if text == "jac":
        return "jac"
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is neither 'jac' nor a number") from None
    if not math.isfinite(v) or v <= 0:
        raise argparse.ArgumentTypeError(f"{text!r} must be a positive number")
    return v


def main(argv=None) -> int:
    ap = _Parser(prog="least_squares.py",
                 description="Solve a meshtwin/problem@1 with scipy.optimize.least_squares "
                             "(sparse finite-difference Jacobian) over a sweep of budgets.")
    ap.add_argument("problem", metavar="PROBLEM.json")
    ap.add_argument("out", metavar="OUT.json")
    ap.add_argument("--budgets", type=_budgets, default=list(DEFAULT_BUDGETS),
                    help="comma-separated max_nfev values (default 1,2,5,10,20,50,100); "
                         "a run with scipy's default budget is always added")
    ap.add_argument("--method", choices=["trf", "dogbox"], default="trf",
                    help="least_squares method ('lm' takes no sparse Jacobian); default trf")
    ap.add_argument("--ftol", type=_tol, default=1e-8)
    ap.add_argument("--xtol", type=_tol, default=1e-8)
    ap.add_argument("--gtol", type=_tol, default=1e-8)
    ap.add_argument("--x-scale", type=_x_scale, default=None,
                    help="least_squares x_scale: a number or 'jac' (default: scipy's, 1 for trf)")
    ap.add_argument("--time-limit", type=_tol, default=None, metavar="SECONDS",
                    help="stop a run at the end of the iteration that passes this wall time "
                         "(status -2); default none")
    args = ap.parse_args(argv)

    try:
        problem = load_problem(args.problem)
    except ProblemError as e:
        print(f"least_squares.py: error: {e}", file=sys.stderr)
        return 2

    doc = solve(problem, args.budgets, method=args.method, ftol=args.ftol, xtol=args.xtol,
                gtol=args.gtol, x_scale=args.x_scale, time_limit=args.time_limit)
    try:
        write_atomic(args.out, doc)
    except OSError as e:
        print(f"least_squares.py: error: cannot write {args.out}: {e.strerror or e}", file=sys.stderr)
        return 1

    p = doc["problem"]
    print(f"{args.problem}: {p['unknowns']} unknowns, {p['rows']} rows, "
          f"start cost {p['start_cost']:.6g}")
    print(f"{'budget':>8} {'seconds':>10} {'nfev':>6} {'calls':>7} {'status':>6} {'cost':>14}")
    for r in doc["runs"]:
        b = "default" if r["budget"] is None else str(r["budget"])
        if r["ok"]:
            print(f"{b:>8} {r['seconds']:10.4f} {r['nfev']:6d} {r['residual_calls']:7d} "
                  f"{r['status']:6d} {r['cost']:14.6g}")
        else:
            print(f"{b:>8} {r['message']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
