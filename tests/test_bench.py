"""``isph bench poisson`` at tiny sizes: the references agree, the table is complete.

No timing is asserted; the benchmark's own comparisons are checked instead: the
cKDTree + COO reference builds the same matrix as the isph pipeline, every
method x preconditioner gets a row, and solves that cannot finish within the
budget are reported as estimates from the probe, marked "est.".
"""

from __future__ import annotations

import argparse
import re

import numpy as np
import pytest
import scipy.sparse as sp

from isph.apps.bench import poisson as bench
from isph.neighbours import find_neighbours
from isph.poisson import PRECONDITIONERS, SOLVERS


def _args(**kw) -> argparse.Namespace:
    p = argparse.ArgumentParser()
    bench.add_arguments(p)
    args = p.parse_args([])
    for k, v in kw.items():
        setattr(args, k, v)
    return args


@pytest.mark.parametrize("dim", [2, 3])
def test_reference_pipeline_builds_the_same_matrix(dim: int) -> None:
    p = bench._problem(dim, 400 if dim == 2 else 343)
    out = bench.bench_stages(p, repeat=1)
    assert out["n"] == p.n and out["pairs_agree"]
    assert out["agreement"] < 1e-12
    # and the reference pairs are exactly the neighbour pattern
    nl = find_neighbours(p.points, p.h)
    i, j, dx, r = bench.reference_neighbours(p.points, 2.0 * p.h)
    pattern = sp.csr_array((np.ones(i.size), (i, j)), shape=(p.n, p.n))
    pattern.sum_duplicates()
    np.testing.assert_array_equal(pattern.indptr, nl.indptr)
    np.testing.assert_array_equal(pattern.indices, nl.indices)
    np.testing.assert_allclose(np.linalg.norm(dx, axis=1), r, rtol=1e-14)


def test_iteration_bytes_count_what_the_recurrences_touch() -> None:
    p = bench._problem(2, 400)
    base = bench._quiet(lambda: bench.solve_poisson(**p.arguments(), maxiter=1))
    A = sp.csr_array(base.matrix)
    n = A.shape[0]
    assert set(SOLVERS) <= set(bench.WORK) and "qmr-S" in bench.WORK
    jacobi = PRECONDITIONERS.get("jacobi")(A)
    csr = 12 * A.nnz + 8 * (n + 1)
    # qmr-S: 21.25 vector passes, one product with A, one Jacobi apply (3 passes)
    assert bench.iteration_bytes("qmr-S", A, jacobi) == pytest.approx(24.25 * 8 * n + csr)
    assert bench.iteration_bytes("qmr", A, jacobi) == pytest.approx(36 * 8 * n + 2 * csr)
    # the Dirichlet system of the benchmark is sign-symmetric: qmr runs its S variant
    assert bench._variant("qmr", A, jacobi) == "qmr-S"
    assert bench._variant("qmr", A, PRECONDITIONERS.get("ilu")(A)) == "qmr"


def test_table_has_every_row_and_marks_estimates(capsys: pytest.CaptureFixture) -> None:
    args = _args(
        sizes="400,900", sizes_3d="343", repeat=1, probe=4, floor_iterations=6,
        max_solve_seconds=0.0,
    )  # fmt: skip
    assert bench.run(args) == 0
    text = capsys.readouterr().out
    blocks = re.split(r"\n== ", text)[1:]
    assert len(blocks) == 3
    rows = re.compile(r"^(\w+)\s+(\w+)\s+(\S+)\s+(\S+)\s+(est\. \w+|\d+|-)\s", re.M)
    for k, block in enumerate(blocks):
        for stage in ("neighbours vs cKDTree", "assembly vs numpy+COO", "neighbours + assembly"):
            assert stage in block
        assert re.search(r"qmr \+ jacobi \(qmr-S\), 6 iterations: .* the floor", block)
        assert "default pipeline (solve_poisson, qmr + amg)" in block
        found = {(m.group(1), m.group(2)): m.group(5) for m in rows.finditer(block)}
        combos = {(m, pc) for m in SOLVERS for pc in PRECONDITIONERS}
        assert combos <= set(found)
        # a zero budget: whatever the probe did not finish is an estimate, never a full
        # run; from the second 2D size on, set-ups predicted from the first exceed it too
        if k != 1:  # estimates, or solves the probe itself finished (ilu here)
            assert all(v.startswith("est.") or int(v) <= 4 for v in found.values()), block
            assert any(v.startswith("est.") for v in found.values())
        else:
            assert all(v == "-" for v in found.values()) and "set-up est." in block
        for line in block.splitlines():
            if "est. " in line and "set-up est." not in line:
                assert "probe" in line
    summary = text.split("\ntargets\n", 1)[1]
    assert "neighbours + assembly vs cKDTree + COO" in summary
    assert re.search(r"grow as n\^[-\d.]+ over 2D n = 441\.\.961", summary)


def test_probe_estimate_against_the_full_solve() -> None:
    """The estimated iteration count is of the order of the measured one."""
    p = bench._problem(2, 1600)
    base = bench._quiet(lambda: bench.solve_poisson(**p.arguments(), maxiter=1))
    A, b = sp.csr_array(base.matrix), base.rhs
    M = PRECONDITIONERS.get("jacobi")(A)
    full = bench.bench_solve(A, b, "cg", "jacobi", M, 0.0, _args(probe=10), 20e9)
    est = bench.bench_solve(
        A, b, "cg", "jacobi", M, 0.0, _args(probe=10, max_solve_seconds=0.0), 20e9
    )
    assert not full["estimated"] and full["converged"]
    assert est["estimated"] and not est["converged"]
    assert full["iterations"] / 4 <= est["iterations"] <= 4 * full["iterations"]


def test_bench_step_split_is_part_of_the_step(capsys: pytest.CaptureFixture) -> None:
    """``isph bench step`` parses; the split of a step never exceeds the step."""
    from isph.apps.bench import step as bench_step
    from isph.apps.cli import build_parser

    args = build_parser().parse_args(["bench", "step", "--sizes", "12", "--steps", "3"])
    assert args.bench_module == "isph.apps.bench.step" and args.sizes == "12"
    import tiny_scenes

    r = bench_step.bench_scene(tiny_scenes.taylor_green(t_end=1e9), steps=3, warmup=1)
    parts = sum(r["split_ms"].values())
    assert 0.0 < parts <= 1.25 * r["ms_per_step"]  # medians of parts vs median of totals
    assert r["fluid_particles"] > 0 and r["iterations"] > 0
    assert r["us_per_particle_step"] == pytest.approx(1e3 * r["ms_per_step"] / r["fluid_particles"])


# --- isph bench peers: the pipeline with a stand-in for PySPH ---------------------------


def _fake_pysph(tmp_path, seconds: float, dt: float):
    """An executable that answers like PySPH's example (any arguments)."""
    exe = tmp_path / "python"
    exe.write_text(
        "#!/bin/sh\n"
        f"echo 'Taylor green vortex problem :: nfluid = 2500, dt = {dt}'\n"
        f"echo 'Run took: {seconds} secs'\n"
    )
    exe.chmod(0o755)
    return str(exe)


def test_peers_reads_pysph_timing_and_reports_the_ratio(tmp_path, capsys) -> None:
    from isph.apps.bench import peers as bench_peers

    assert bench_peers.run_took("Setup took: 0.1 secs\ndt = 0.005\nRun took: 5.45 secs") == (
        5.45,
        0.005,
    )
    with pytest.raises(ValueError, match="Run took"):
        bench_peers.run_took("crashed")
    python = _fake_pysph(tmp_path, 2.0, 0.004)
    assert bench_peers.pysph_step(python, 8, 100.0, 40).ms_per_step == pytest.approx(50.0)
    p = argparse.ArgumentParser()
    bench_peers.add_arguments(p)
    args = p.parse_args(["--nx", "8", "--steps", "3", "--repeat", "1", "--pysph-python", python])
    assert bench_peers.run(args) == 0
    out = capsys.readouterr().out
    lines = out.splitlines()
    rows = {ln.split()[0]: ln.split() for ln in lines if ln[:8] in ("PySPH   ", "isph    ")}
    pysph_ms, isph_ms = float(rows["PySPH"][1]), float(rows["isph"][1])
    assert pysph_ms == pytest.approx(2000.0 / 3, rel=1e-3)
    ratio = float(out.split("PySPH / isph: x")[1].split()[0])
    assert ratio == pytest.approx(pysph_ms / isph_ms, rel=0.02)


def test_peers_without_pysph_says_how_to_install(capsys) -> None:
    import sys

    from isph.apps.bench import peers as bench_peers

    if bench_peers.has_pysph(sys.executable):
        pytest.skip("PySPH is installed here")
    p = argparse.ArgumentParser()
    bench_peers.add_arguments(p)
    assert bench_peers.run(p.parse_args([])) == 2
    err = capsys.readouterr().err
    assert "pip install --no-build-isolation pysph==1.0b2" in err and "mpi4py" in err


def test_krylov_bench_solves_the_steps_system_both_ways() -> None:
    """`isph bench krylov`: the captured pressure system is the step's (consistent: a
    direct solve of K assembled meets it), and isph's and scipy's loops both reach the
    tolerance on it with the same operator and preconditioner; the ratio is scipy's
    median time over isph's.  (No timing is asserted.)"""
    import scipy.sparse.linalg as spla
    from tiny_scenes import oscillating_lid

    from isph.apps.bench import krylov

    K, b, M = krylov.pressure_system(oscillating_lid(), steps=2)
    A = sp.csc_matrix(K.tocsr())
    x = spla.spsolve(A, b)
    assert np.linalg.norm(b - A @ x) <= 1e-10 * np.linalg.norm(b)
    for method in krylov.METHODS:
        r = krylov.compare(K, b, M, method, rtol=1e-6, repeat=1)
        assert r["isph_residual"] <= 1e-6 and r["scipy_residual"] <= 1e-5
        assert r["isph_iterations"] > 0 and r["scipy_iterations"] > 0
        assert r["ratio"] == pytest.approx(r["scipy_ms"] / r["isph_ms"])
