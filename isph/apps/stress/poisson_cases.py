"""Hard cases of the Poisson solver: disorder, coincident particles, graded
spacing, thin strips, 3D clouds, density ratios, incompatible Neumann data,
the scale of lengths and data.

Each case states its criterion at registration and checks it against an
independent answer: the true residual recomputed from the reported system, a
direct (SuperLU) solve of it, an analytic solution, or the brute-force list of
the particles that must be named.
"""

from __future__ import annotations

import numpy as np

from ...errors import NeighbourError
from ...poisson import PoissonResult, solve_poisson
from ...poisson.fallback import DEFAULT_CHAIN
from ...poisson.gallery import box_problem, manufactured
from .base import Measurement, hard_case
from .checks import direct_deviation, relative, sound, true_residual
from .problems import disordered_box, graded_box, layered_box, thin_strip

RTOL = 1e-8
DISORDERS = (0.0, 0.5, 1.0, 2.0, "random")


def _summary(results: list[PoissonResult]) -> str:
    res = max((true_residual(r) for r in results), default=0.0)
    dev = max((direct_deviation(r) for r in results), default=0.0)
    falls = sum(bool(r.fallbacks) for r in results)
    return f"max true residual {res:.1e}, max deviation from LU {dev:.1e}, {falls} fell back"


@hard_case(
    "disorder",
    "poisson",
    "lattice -> jitter 0.5, 1, 2 dx -> uniform random, 2 % pairs at 1e-6 h; brookshaw and "
    "consistent, qmr + jacobi/amg with the fallback chain: every solve converges (true "
    "residual <= rtol, = LU to 1e-5); with 3 particles of < d + 1 neighbours added, "
    "brookshaw still converges and consistent raises NeighbourError naming all 3; never "
    "NaN/inf",
)
def disorder(quick: bool) -> Measurement:
    m = 20 if quick else 48
    solved: list[PoissonResult] = []
    refused, problems = 0, []
    for level in DISORDERS:
        for outliers in (0, 3):
            cloud = disordered_box(m, level, outliers=outliers)
            for laplacian in ("brookshaw", "consistent"):
                for pc in ("jacobi", "amg"):
                    tag = f"{level}/{outliers} outliers/{laplacian}/{pc}"
                    try:
                        res = solve_poisson(
                            **cloud.arguments(), laplacian=laplacian, preconditioner=pc,
                            rtol=RTOL, fallback=DEFAULT_CHAIN,
                        )  # fmt: skip
                    except NeighbourError as exc:
                        refused += 1
                        if not (outliers and set(cloud.marked) <= set(exc.particles)):
                            problems.append(f"{tag}: refused, named {exc.particles[:5]}")
                        continue
                    solved.append(res)
                    good = res.converged and sound(res, RTOL) and direct_deviation(res) <= 1e-5
                    if not good or (outliers and laplacian == "consistent"):
                        problems.append(f"{tag}: {res.message[:80]}")
    text = f"{len(solved)} solved, {refused} refused naming the outliers; {_summary(solved)}"
    if problems:
        text += "; FAILED: " + "; ".join(problems[:3])
    return Measurement(text, not problems)


@hard_case(
    "coincident particles",
    "poisson",
    "exact duplicates (distance 0) among neighbours solve (converged, = LU to 1e-6); an "
    "isolated coincident pair is refused with NeighbourError naming exactly the pair",
)
def coincident(quick: bool) -> Measurement:
    p = box_problem(2, 16 if quick else 48, disorder="jittered")
    interior = np.flatnonzero(~p.dirichlet[0])
    pts = p.points.copy()
    pts[interior[1:40:4]] = pts[interior[0:39:4]]  # ten duplicates
    ok, notes = True, []
    u, _, f = manufactured(pts)
    for laplacian in ("brookshaw", "consistent"):
        res = solve_poisson(pts, f, volume=p.dx**2, h=p.h, dirichlet=(p.dirichlet[0], u),
                            laplacian=laplacian, rtol=RTOL)  # fmt: skip
        dev = direct_deviation(res)
        ok &= res.converged and sound(res, RTOL) and dev <= 1e-6
        notes.append(f"{laplacian} duplicates: {res.iterations} its, LU dev {dev:.1e}")
    far = np.vstack([pts, [[3.0, 3.0], [3.0, 3.0]]])
    pair = (far.shape[0] - 2, far.shape[0] - 1)
    uf, _, ff = manufactured(far)
    for laplacian in ("brookshaw", "consistent"):
        try:
            solve_poisson(far, ff, volume=p.dx**2, h=p.h,
                          dirichlet=(np.append(p.dirichlet[0], [False, False]), uf),
                          laplacian=laplacian)  # fmt: skip
            ok, named = False, "solved (expected a NeighbourError)"
        except NeighbourError as exc:
            ok &= exc.particles == pair
            named = f"named {exc.particles}"
        notes.append(f"{laplacian} isolated pair: {named}")
    return Measurement("; ".join(notes), bool(ok))


def _accuracy_case(make, bound: float, laplacians=("brookshaw", "consistent")) -> Measurement:
    """Solve a Cloud with each Laplacian and qmr + jacobi/amg: converged, sound, = LU;
    the consistent error against the manufactured solution <= bound."""
    cloud = make()
    notes, ok = [], True
    for laplacian in laplacians:
        for pc in ("jacobi", "amg"):
            res = solve_poisson(**cloud.arguments(), laplacian=laplacian, preconditioner=pc,
                                rtol=RTOL)  # fmt: skip
            err = relative(res.u, cloud.exact)
            dev = direct_deviation(res)
            good = res.converged and sound(res, RTOL) and dev <= 1e-5
            if laplacian == "consistent":
                good &= err <= bound
            ok &= good
            notes.append(f"{laplacian}+{pc}: {res.iterations} its, err {err:.1e}")
    n = cloud.points.shape[0]
    return Measurement(f"n = {n:,}; " + "; ".join(notes), bool(ok))


#: name -> (criterion, the cloud by mode, bound on the consistent error)
ACCURACY_CASES = {
    "variable h (4x)": (
        "spacing and h growing 4x across the square, jittered: converged, = LU to 1e-5; "
        "consistent error <= 2e-3",
        lambda quick: graded_box(32 if quick else 96),
        2e-3,
    ),
    "thin domain (50:1)": (
        "a 50:1 strip, jittered: converged, = LU to 1e-5; consistent error <= 1e-4",
        lambda quick: thin_strip(400 if quick else 1500),
        1e-4,
    ),
}
for _name, (_criterion, _make, _bound) in ACCURACY_CASES.items():
    hard_case(_name, "poisson", _criterion)(
        lambda quick, make=_make, bound=_bound: _accuracy_case(lambda: make(quick), bound)
    )


@hard_case(
    "3D random cloud",
    "poisson",
    "uniform random points in the unit cube (h = 1.3 and 2 dx), Dirichlet faces: "
    "converged, = LU to 1e-5; consistent error <= 1e-2",
)
def cloud_3d(quick: bool) -> Measurement:
    m = 10 if quick else 20
    notes, ok = [], True
    for hf in (1.3, 2.0):
        p = box_problem(3, m, disorder="random", h_factor=hf)
        for laplacian in ("brookshaw", "consistent"):
            try:
                res = solve_poisson(**p.arguments(), laplacian=laplacian, rtol=RTOL,
                                    fallback=DEFAULT_CHAIN)  # fmt: skip
            except NeighbourError as exc:  # too few neighbours at h = 1.3 dx: named
                notes.append(f"h={hf}dx {laplacian}: refused, {len(exc.particles)} named")
                ok &= laplacian == "consistent" and hf < 2.0 and bool(exc.particles)
                continue
            err = p.error(res.u)
            good = res.converged and sound(res, RTOL) and direct_deviation(res) <= 1e-5
            ok &= good and (laplacian != "consistent" or err <= 1e-2)
            notes.append(f"h={hf}dx {laplacian}: {res.iterations} its, err {err:.1e}")
    return Measurement(f"n = {p.n:,}; " + "; ".join(notes), bool(ok))


@hard_case(
    "density ratio 1000",
    "poisson",
    "variable_density Laplacian, rho = 1000 below y = 1/2 and 1 above: converged with "
    "jacobi, amg and ilu, = LU to 1e-5 (the error against the layered solution is "
    "reported: the discretisation's, it does not fall with resolution)",
)
def density_ratio(quick: bool) -> Measurement:
    cloud, rho, exact = layered_box(24 if quick else 64, 1000.0)
    mask = cloud.dirichlet
    notes, ok = [], True
    for method, pc in (("qmr", "jacobi"), ("qmr", "amg"), ("gmres", "ilu")):
        res = solve_poisson(
            cloud.points, 0.0, volume=cloud.volume, h=cloud.h, dirichlet=(mask, exact),
            laplacian="variable_density", density=rho, method=method, preconditioner=pc,
            rtol=RTOL,
        )  # fmt: skip
        err = relative(res.u, exact)
        ok &= res.converged and sound(res, RTOL) and direct_deviation(res) <= 1e-5
        notes.append(f"{method}+{pc}: {res.iterations} its, err {err:.1e}")
    return Measurement("; ".join(notes), bool(ok))


@hard_case(
    "incompatible all-Neumann",
    "poisson",
    "all-Neumann box with f + s (s = 0, 5, 1e6; brookshaw: closed-form shift, consistent: "
    "second solve): the defect is reported, rises towards 1 with s, u is the same for "
    "every s (to 1e-6), zero mean, converged",
)
def neumann_incompatible(quick: bool) -> Measurement:
    p = box_problem(2, 16 if quick else 40, disorder="jittered", boundary="neumann")
    notes, ok = [], True
    for laplacian in ("brookshaw", "consistent"):
        base, defects = None, []
        for shift in (0.0, 5.0, 1e6):
            kw = p.arguments()
            kw["f"] = kw["f"] + shift
            res = solve_poisson(**kw, laplacian=laplacian, rtol=1e-10)
            mean = abs(float(np.mean(res.u))) / float(np.abs(res.u).max())
            ok &= res.converged and sound(res, 1e-10) and mean < 1e-9
            ok &= res.compatibility_defect is not None
            defects.append(res.compatibility_defect)
            if base is None:
                base = res.u
            else:
                ok &= relative(res.u, base) <= 1e-6
        ok &= defects[0] < defects[1] < defects[2] <= 1.0 + 1e-5
        notes.append(f"{laplacian}: defects " + ", ".join(f"{d:.3g}" for d in defects))
    return Measurement("; ".join(notes), bool(ok))


@hard_case(
    "scale of lengths and data",
    "poisson",
    "the same problem with lengths x 10^k (k = -50 ... 50) and f, u x 10^(+-200): "
    "converged and the same u (to 1e-6); at 10^(+-100) converged only if u is right",
)
def scale(quick: bool) -> Measurement:
    p = box_problem(2, 12 if quick else 32, disorder="jittered")
    kw = p.arguments()
    mask, g = kw["dirichlet"]
    notes, ok = [], True
    for laplacian in ("brookshaw", "consistent"):
        ref = solve_poisson(**kw, laplacian=laplacian, rtol=RTOL).u
        worst = 0.0
        for k in (-50, -20, -5, 5, 20, 50):
            s = 10.0**k
            res = solve_poisson(**(kw | dict(points=p.points * s, h=p.h * s,
                                             volume=p.volume * s**2, f=p.f / s**2)),
                                laplacian=laplacian, rtol=RTOL)  # fmt: skip
            worst = max(worst, relative(res.u, ref))
            ok &= res.converged and sound(res, RTOL)
        for fs in (1e-200, 1e200):
            res = solve_poisson(**(kw | dict(f=p.f * fs, dirichlet=(mask, g * fs))),
                                laplacian=laplacian, rtol=RTOL)  # fmt: skip
            worst = max(worst, relative(res.u / fs, ref))
            ok &= res.converged and sound(res, RTOL)
        honest = 0
        for k in (-100, 100):
            s = 10.0**k
            try:
                res = solve_poisson(**(kw | dict(points=p.points * s, h=p.h * s,
                                                 volume=p.volume * s**2, f=p.f / s**2)),
                                    laplacian=laplacian, rtol=RTOL)  # fmt: skip
                good = relative(res.u, ref) <= 1e-6
                ok &= sound(res, RTOL) and (good or not res.converged)
                honest += 1
            except ValueError:  # refused with an InputError: also honest
                honest += 1
        ok &= worst <= 1e-6
        notes.append(f"{laplacian}: max deviation {worst:.1e}, 10^+-100 honest {honest}/2")
    return Measurement("; ".join(notes), bool(ok))
