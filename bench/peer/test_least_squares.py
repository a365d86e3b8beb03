#!/usr/bin/env python3
"""Tests of the least-squares peer: plain asserts, no pytest needed.

    "$(bench/peer/install.sh)" bench/peer/test_least_squares.py

Runs every test_* function and ends with a line 'N passed, N failed'; exits 1 on a failure.
(pytest also collects this file, if someone has it.)
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
import tempfile
import traceback

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)

import least_squares as L  # noqa: E402
import make_problem as M  # noqa: E402


def doc(particles, goals, *, vertex_count, fixed=None, faces=(), vertex_normals=None,
        members=()):
    """A problem document from parts; defaults: nothing fixed, start normals +z."""
    return {
        "format": L.PROBLEM_FORMAT,
        "particles": [list(map(float, p)) for p in particles],
        "fixed": list(fixed) if fixed is not None else [False] * len(particles),
        "vertex_count": vertex_count,
        "faces": [list(f) for f in faces],
        "vertex_normals": vertex_normals if vertex_normals is not None
        else [[0.0, 0.0, 1.0]] * vertex_count,
        "members": list(members),
        "goals": list(goals),
    }


def raw(d):
    p = L.Problem(d)
    return p.raw_residuals(p.x0)


def close(a, b, tol=1e-12):
    a, b = np.asarray(a, float), np.asarray(b, float)
    return a.shape == b.shape and bool(np.all(np.abs(a - b) <= tol))


# A member from vertex 0 to vertex 1 through particle 2 (the vertices' start normals +z).
def three_particle_bend(mid, end, rest, member_normal=(0.0, 1.0, 0.0), **kw):
    return doc(
        [(0, 0, 0), end, mid],
        [{"kind": "bend", "particles": [0, 2, 1], "rest": rest, "member": 0, "weight": 1.0,
          "lateral_weight": 1.0}],
        vertex_count=2,
        members=[{"particles": [0, 2, 1], "vertices": [0, 1], "normal": list(member_normal)}],
        **kw,
    )


# ------------------------------------------------------------------------------------------
# (a) residuals against analytic cases


def test_distance_and_anchor_plane():
    d = doc([(0, 0, 0), (0.3, 0.4, 0.0), (1, 2, 3)], [
        {"kind": "distance", "particles": [0, 1], "rest": 0.4, "weight": 4.0},
        {"kind": "anchor_plane", "particles": [0, 2], "normal": [0.0, 0.6, 0.8], "weight": 9.0},
    ], vertex_count=0)
    assert close(raw(d), [0.5 - 0.4, 0.6 * 2 + 0.8 * 3]), raw(d)
    p = L.Problem(d)
    # Weighted: sqrt(w) r, energy sum 1/2 w r^2.
    f = p.residuals(p.start())
    assert close(f, [2.0 * 0.1, 3.0 * 3.6]), f
    assert abs(p.energy(p.start()) - (0.5 * 4 * 0.01 + 0.5 * 9 * 3.6**2)) < 1e-12


def test_straight_member_has_no_bend():
    r = raw(three_particle_bend((0.5, 0, 0), (1, 0, 0), rest=0.0))
    assert close(r, [0.0, 0.0]), r
    r = raw(three_particle_bend((0.5, 0, 0), (1, 0, 0), rest=0.3))
    assert close(r, [-0.3, 0.0]), r


def test_right_angle_bend():
    # Chord (1,0,1), normals +z: member normal cross(2z, chord) = +y. The joint sits above
    # the chord (toward the normal): in-plane angle +pi/2; lateral axis in the plane: 0.
    r = raw(three_particle_bend((0, 0, 1), (1, 0, 1), rest=0.25))
    assert close(r, [math.pi / 2 - 0.25, 0.0]), r
    # Mirrored below the chord: -pi/2.
    r = raw(three_particle_bend((1, 0, 0), (1, 0, 1), rest=0.25))
    assert close(r, [-math.pi / 2 - 0.25, 0.0]), r


def test_sideways_bend_is_lateral_and_degenerate_row_is_zero():
    # A right-angle turn in the xy plane (normal +z): all lateral (-pi/2); the in-plane row
    # has s = 0 and cdot = 0, below 1e-30, so it is 0 (not -rest).
    r = raw(three_particle_bend((0.5, 0.5, 0), (1, 0, 0), rest=0.2))
    assert close(r, [0.0, -math.pi / 2]), r


def turning_problem(theta, rest, delta, weight=1.0):
    # A member from vertex 0 to vertex 1 (chord along x, start normals +z: bending-plane
    # normal +y); its span's turning from the direction 0 -> 2 to the direction 3 -> 4, which
    # turns by theta toward -z (a positive in-plane angle about +y).
    d = (math.cos(theta), 0.0, -math.sin(theta))
    return doc(
        [(0, 0, 0), (1, 0, 0), (0.1, 0, 0), (0.2, 0, 0),
         (0.2 + 0.1 * d[0], 0.0, 0.1 * d[2])],
        [{"kind": "turning", "particles": [0, 2, 3, 4], "rest": rest, "member": 0,
          "delta": delta, "weight": weight}],
        vertex_count=2,
        members=[{"particles": [0, 2, 3, 4, 1], "vertices": [0, 1], "normal": [0, 1, 0]}],
    )


def test_turning_row_is_the_pseudo_huber_transform():
    # t = theta - rest; r = t sqrt(2 / (s + 1)), s = sqrt(1 + (t / delta)^2), and the energy
    # 1/2 w r^2 = w delta^2 (s - 1): quadratic below delta, linear above.
    for theta, rest, delta in [(0.3, 0.1, 0.1), (-0.2, 0.05, 0.02), (0.1001, 0.1, 0.1)]:
        t = theta - rest
        s = math.sqrt(1 + (t / delta) ** 2)
        r = raw(turning_problem(theta, rest, delta))
        assert close(r, [t * math.sqrt(2 / (s + 1))], 1e-12), (theta, r)
        p = L.Problem(turning_problem(theta, rest, delta, weight=3.0))
        assert abs(p.energy(p.start()) - 3.0 * delta**2 * (s - 1)) < 1e-12
    # Far above the transition the energy grows as w delta |t|.
    p = L.Problem(turning_problem(0.6, 0.0, 1e-3, weight=2.0))
    assert abs(p.energy(p.start()) / (2.0 * 1e-3 * 0.6) - 1) < 1e-2
    # A turning row with delta 0 is refused, naming the field.
    try:
        L.Problem(turning_problem(0.3, 0.1, 0.0))
        raise AssertionError("delta 0 accepted")
    except L.ProblemError as e:
        assert "goals[0].delta" in str(e), e


def test_member_normal_recomputed_from_faces():
    # One quad (0,1,2,3) in the xy plane, counter-clockwise: computed vertex normals +z, while
    # the start normals say +x (and would give no axis) and the member's start normal says -y.
    h = 0.1
    quad = [(0, 0, 0), (1, 0, 0), (1, 1, 0), (0, 1, 0)]
    d = doc(quad + [(0.5, 0, h)], [
        {"kind": "bend", "particles": [0, 4, 1], "rest": 0.0, "member": 0, "weight": 1.0,
         "lateral_weight": 1.0}],
        vertex_count=4, faces=[[0, 1, 2, 3]], vertex_normals=[[1.0, 0.0, 0.0]] * 4,
        members=[{"particles": [0, 4, 1], "vertices": [0, 1], "normal": [0.0, -1.0, 0.0]}])
    p = L.Problem(d)
    assert close(p.vertex_normals(p.x0), [[0, 0, 1]] * 4)
    expect = math.atan2(h, 0.25 - h * h)
    assert close(p.raw_residuals(p.x0), [expect, 0.0]), p.raw_residuals(p.x0)
    # Collapse the quad to a segment: zero crosses, so the start normals (+x) are used, the
    # axis cross(2x, chord x) vanishes, and the member's start normal (-y) flips the angle.
    x = p.x0.copy()
    x[2] = (1, 0, 0)
    x[3] = (0, 0, 0)
    assert close(p.vertex_normals(x), [[1, 0, 0]] * 4)
    assert close(p.raw_residuals(x), [-expect, 0.0]), p.raw_residuals(x)


def test_coplanar_planar_group_is_zero():
    # Four points on the tilted plane z = 0.3 x - 0.2 y + 1.
    pts = [(x, y, 0.3 * x - 0.2 * y + 1) for x, y in [(0, 0), (1, 0.2), (0.4, 1), (-0.5, 0.7)]]
    d = doc(pts, [{"kind": "coplanar", "particles": [0, 1, 2, 3], "vertex": 0, "weight": 1.0}],
            vertex_count=1)
    assert close(raw(d), [0, 0, 0, 0], tol=1e-12), raw(d)


def test_coplanar_out_of_plane_and_orientation():
    # Centroid 0, scatter diag(2, 2, 4 h^2): plane z = 0, distances +-h, signed along the
    # vertex normal.
    h = 0.05
    pts = [(1, 0, h), (-1, 0, h), (0, 1, -h), (0, -1, -h)]
    goal = {"kind": "coplanar", "particles": [0, 1, 2, 3], "vertex": 0, "weight": 1.0}
    up = doc(pts, [goal], vertex_count=1, vertex_normals=[[0.0, 0.0, 1.0]])
    down = doc(pts, [goal], vertex_count=1, vertex_normals=[[0.0, 0.0, -1.0]])
    assert close(raw(up), [h, h, -h, -h]), raw(up)
    assert close(raw(down), [-h, -h, h, h]), raw(down)


def test_coplanar_groups_of_different_sizes_keep_their_rows():
    h = 0.05
    pts = [(1, 0, h), (-1, 0, h), (0, 1, -h), (0, -1, -h), (2, 0, 0), (3, 0, 0), (2, 1, 0)]
    d = doc(pts, [
        {"kind": "coplanar", "particles": [0, 1, 2, 3], "vertex": 0, "weight": 1.0},
        {"kind": "coplanar", "particles": [4, 5, 6], "vertex": 0, "weight": 1.0}],
        vertex_count=1)
    # Grouped by size (3 first), goal order kept within a size.
    assert close(raw(d), [0, 0, 0, h, h, -h, -h]), raw(d)


# ------------------------------------------------------------------------------------------
# (b) a grid problem: least_squares lowers the cost and converges


def test_grid_solve_converges_and_budgets_are_prefixes():
    p = L.Problem(M.grid_problem(4, 4, segments=3, stretch=0.97, curl=0.5))
    assert p.n_unknowns == 3 * int((~p.fixed).sum()) and p.fixed.sum() == 4
    budgets = [1, 3, 10]
    res = L.solve(p, budgets)
    runs = res["runs"]
    assert [r["budget"] for r in runs] == budgets + [None]
    assert all(r["ok"] for r in runs), [r["message"] for r in runs]
    start = res["problem"]["start_cost"]
    assert start > 0
    # Budget 1 is the start itself; a budget caps nfev.
    assert abs(runs[0]["cost"] - start) <= 1e-12 * start
    for r in runs[:-1]:
        assert r["nfev"] <= r["budget"] and r["status"] == 0, r
    # Each budget's run is a prefix of the next (trf accepts only descending steps).
    costs = [r["cost"] for r in runs]
    assert all(b <= a * (1 + 1e-12) for a, b in zip(costs, costs[1:])), costs
    conv = runs[-1]
    assert conv["success"] and conv["status"] > 0, conv["message"]
    assert conv["cost"] < 0.5 * start, (conv["cost"], start)
    assert conv["optimality"] < 1e-3 * runs[0]["optimality"], conv["optimality"]
    # Reported cost is the energy of the reported vertices (with the interior particles the
    # run found): the anchors did not move and every vertex is finite.
    verts = np.array(conv["vertices"])
    assert verts.shape == (p.vertex_count, 3) and np.all(np.isfinite(verts))
    assert np.array_equal(verts[p.fixed[: p.vertex_count]], p.x0[: p.vertex_count][p.fixed[: p.vertex_count]])
    # The curl (positive in-plane rest along x) lifts the free edge out of the plane.
    assert np.max(np.abs(verts[:, 2])) > 0.01, verts[:, 2]


# ------------------------------------------------------------------------------------------
# (c) sparsity covers the observed Jacobian


def dense_fd_jacobian(p, z, h=1e-6):
    f0 = p.residuals(z)
    jac = np.zeros((len(f0), len(z)))
    for j in range(len(z)):
        zp, zm = z.copy(), z.copy()
        zp[j] += h
        zm[j] -= h
        jac[:, j] = (p.residuals(zp) - p.residuals(zm)) / (2 * h)
    return jac


def test_sparsity_covers_finite_difference_jacobian():
    d = M.grid_problem(3, 3, segments=3, stretch=1.02, curl=0.8, seed=3)
    rng = np.random.default_rng(7)
    x = np.array(d["particles"])
    x[~np.array(d["fixed"])] += 0.02 * rng.standard_normal((int((~np.array(d["fixed"])).sum()), 3))
    d["particles"] = x.tolist()
    p = L.Problem(d)
    pattern = p.sparsity().toarray() != 0
    jac = dense_fd_jacobian(p, p.start())
    observed = np.abs(jac) > 1e-7
    missing = observed & ~pattern
    assert not missing.any(), f"{missing.sum()} observed nonzeros outside the pattern, rows {np.unique(np.nonzero(missing)[0])}"
    # The pattern is sparse, and the member-frame dependencies (faces at the end vertices)
    # are real: some observed nonzeros lie outside the rows' own particles.
    assert pattern.mean() < 0.5, pattern.mean()
    own = np.zeros_like(pattern)
    rows, cols = [], []
    for k, (a, b) in enumerate(zip(p.d_a, p.d_b)):
        rows += [k, k]
        cols += [a, b]
    base = len(p.d_a)
    for i, (a, b, c) in enumerate(zip(p.b_a, p.b_b, p.b_c)):
        for r in (base + 2 * i, base + 2 * i + 1):
            rows += [r] * 3
            cols += [a, b, c]
    for r, k in zip(rows, cols):
        if p.col_of[k] >= 0:
            own[r, 3 * p.col_of[k]: 3 * p.col_of[k] + 3] = True
    bend_rows = slice(base, base + 2 * len(p.b_a))
    assert (observed[bend_rows] & ~own[bend_rows]).any(), "no bend row depends on face vertices"


# ------------------------------------------------------------------------------------------
# The command line


def run_cli(*args):
    return subprocess.run([sys.executable, os.path.join(HERE, "least_squares.py"), *args],
                          capture_output=True, text=True, timeout=600)


def no_constants(name):
    raise AssertionError(f"{name} in the output")


def test_cli_writes_result_document():
    with tempfile.TemporaryDirectory() as t:
        prob, out = os.path.join(t, "p.json"), os.path.join(t, "out.json")
        with open(prob, "w") as f:
            json.dump(M.grid_problem(3, 3, segments=2, stretch=0.97, curl=0.3), f)
        r = run_cli(prob, out, "--budgets", "1,4")
        assert r.returncode == 0, r.stderr
        with open(out) as f:
            res = json.loads(f.read(), parse_constant=no_constants)
        assert res["format"] == L.RESULT_FORMAT
        assert res["scipy"] and res["numpy"] and res["python"]
        assert [x["budget"] for x in res["runs"]] == [1, 4, None]
        for x in res["runs"]:
            assert x["ok"] and x["seconds"] > 0 and len(x["vertices"]) == 9, x
            assert x["residual_calls"] > x["nfev"]  # the Jacobian's evaluations are extra
        assert sorted(os.listdir(t)) == ["out.json", "p.json"]  # no temp file left


def test_cli_rejects_malformed_problem_naming_the_field():
    good = M.grid_problem(2, 2, segments=2)
    cases = []
    bad = json.loads(json.dumps(good))
    bad["goals"][3]["particles"][1] = 999
    cases.append((bad, "goals[3].particles[1]"))
    bad = json.loads(json.dumps(good))
    del bad["fixed"]
    cases.append((bad, "fixed: missing"))
    bad = json.loads(json.dumps(good))
    bad["members"][1]["normal"] = [0, 1]
    cases.append((bad, "members[1].normal"))
    bad = json.loads(json.dumps(good))
    bad["goals"][0]["kind"] = "spring"
    cases.append((bad, "goals[0].kind"))
    bad = json.loads(json.dumps(good))
    bad["format"] = "meshtwin/problem@2"
    cases.append((bad, "format"))
    with tempfile.TemporaryDirectory() as t:
        prob, out = os.path.join(t, "p.json"), os.path.join(t, "out.json")
        for d, needle in cases:
            with open(prob, "w") as f:
                json.dump(d, f)
            r = run_cli(prob, out)
            assert r.returncode == 2, (needle, r.returncode, r.stderr)
            assert needle in r.stderr and "p.json" in r.stderr, (needle, r.stderr)
            assert not os.path.exists(out)
        with open(prob, "w") as f:
            f.write('{"format": "meshtwin/problem@1", "particles": [[0, 0, NaN]]}')
        r = run_cli(prob, out)
        assert r.returncode == 2 and "NaN" in r.stderr, r.stderr
        with open(prob, "w") as f:
            f.write("{not json")
        r = run_cli(prob, out)
        assert r.returncode == 2 and "not JSON" in r.stderr and "line 1" in r.stderr, r.stderr
        r = run_cli(prob, out, "--budgets", "1,0")
        assert r.returncode == 2 and "budget" in r.stderr, r.stderr
        assert sorted(os.listdir(t)) == ["p.json"]


def test_nothing_free_is_a_failed_run_not_nan():
    d = M.grid_problem(2, 2, segments=1)
    d["fixed"] = [True] * len(d["particles"])
    res = L.solve(L.Problem(d), [1])
    assert [r["ok"] for r in res["runs"]] == [False, False]
    assert all("no free particle" in r["message"] for r in res["runs"])
    json.dumps(res, allow_nan=False)


# ------------------------------------------------------------------------------------------


def main() -> int:
    tests = [(n, f) for n, f in sorted(globals().items()) if n.startswith("test_") and callable(f)]
    passed = failed = 0
    for name, fn in tests:
        try:
            fn()
        except Exception:
            failed += 1
            print(f"FAIL {name}")
            traceback.print_exc()
        else:
            passed += 1
            print(f"ok   {name}")
    print(f"{passed} passed, {failed} failed")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
