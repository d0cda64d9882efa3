"""The closest point on a triangle (solver.closest_points.closest_point_barycentric), the
one the fit, the landmarks read from vertex weights and the carried pieces use, against the
benchmarks' own implementation of the same construction (benchmarks/register_baseline.py,
kept apart so that the peers' environment runs it without the solver)."""

import sys

import numpy as np

from helpers import REPO
from solver.closest_points import ClosestLoopPoints, closest_point_barycentric

sys.path.insert(0, str(REPO / "benchmarks"))
from register_baseline import closest_point_on_triangles  # noqa: E402


def test_it_agrees_with_the_benchmarks_closest_point_in_every_region():
    rng = np.random.default_rng(7)
    A, B, C = (rng.normal(size=(3000, 3)) for _ in range(3))
    # points anywhere, and points just off each corner and each edge's midpoint
    P = np.concatenate([rng.normal(size=(3000, 3)) * 2,
                        A[:500] + 1e-9 * rng.normal(size=(500, 3)),
                        0.5 * (B[:500] + C[:500]) + 0.1 * rng.normal(size=(500, 3))])
    T = [np.concatenate([X, X[:500], X[:500]]) for X in (A, B, C)]
    bary = closest_point_barycentric(P, *T)
    assert np.all(bary >= 0) and np.allclose(bary.sum(axis=1), 1, atol=1e-15)
    Q = np.einsum("ij,ijk->ik", bary, np.stack(T, axis=1))
    assert np.abs(Q - closest_point_on_triangles(P, *T)).max() < 1e-12


def test_closest_points_on_a_loop_match_every_edge():
    # a wobbly closed curve; points near it: the nearest point over all edges
    rng = np.random.default_rng(7)
    a = np.sort(rng.uniform(0, 2 * np.pi, 80))
    V = np.column_stack([np.cos(a) * (1 + 0.2 * np.sin(3 * a)), np.sin(a), 0.1 * np.cos(5 * a)])
    loop = rng.permutation(80)
    V = V[np.argsort(loop)]  # the loop's order is not the vertex order
    Q = V[loop[rng.integers(0, 80, 200)]] + rng.normal(0, 0.05, (200, 3))
    edge, s, P = ClosestLoopPoints(V, loop).query(Q)
    A, B = V[loop], V[np.roll(loop, -1)]
    assert np.all((s >= 0) & (s <= 1))
    assert np.allclose(P, (1 - s)[:, None] * A[edge] + s[:, None] * B[edge])
    t = np.clip(np.einsum("qej,ej->qe", Q[:, None] - A[None], B - A) / ((B - A) ** 2).sum(axis=1), 0, 1)
    brute = np.linalg.norm(A[None] + t[..., None] * (B - A)[None] - Q[:, None], axis=2).min(axis=1)
    assert np.allclose(np.linalg.norm(P - Q, axis=1), brute, atol=1e-12)
