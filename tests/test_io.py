"""Tests for isph.io: VTU frames, PVD series, checkpoints, CSV tables, atomic writes.

Frames are read back by three independent readers (meshio, pyvista/VTK and real
ParaView through pvbatch); atomicity is tested by failing writes and by killing a
writing process with SIGKILL.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import textwrap
import time
import xml.etree.ElementTree as ET
from pathlib import Path

import meshio
import numpy as np
import pytest
import pyvista

from isph.errors import InputError
from isph.io import (
    FrameWriter,
    PVDSeries,
    append_csv,
    atomic_write,
    atomic_write_text,
    checkpoint_path,
    latest_checkpoint,
    list_checkpoints,
    load_checkpoint,
    read_csv,
    read_frame,
    read_pvd,
    save_checkpoint,
    write_csv,
    write_frame,
)
from isph.io.atomic import TEMP_MARKER, remove_stale_temporaries

REPO = Path(__file__).resolve().parents[1]
VTK_VERTEX = 1


def temporaries(folder: Path) -> list[Path]:
    return sorted(p for p in folder.rglob(f"*{TEMP_MARKER}*"))


def particle_fields(n: int, d: int, seed: int = 0) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """Points and one field of each kind a run writes (scalar, vector, int, flag)."""
    rng = np.random.default_rng(seed)
    x = rng.standard_normal((n, d))
    fields = {
        "pressure": rng.standard_normal(n),
        "velocity": rng.standard_normal((n, d)),
        "density": rng.random(n).astype(np.float32),
        "kind": rng.integers(0, 3, n).astype(np.int32),
        "id": np.arange(n, dtype=np.int64) * 2**40,
        "free_surface": rng.random(n) < 0.3,
    }
    return x, fields


def padded(a: np.ndarray) -> np.ndarray:
    """What the file must hold: (n, d) padded with zeros to (n, 3), bool as uint8."""
    if a.dtype == bool:
        return a.astype(np.uint8)
    if a.ndim == 2 and a.shape[1] < 3:
        return np.hstack([a, np.zeros((a.shape[0], 3 - a.shape[1]), a.dtype)])
    return a


def assert_same_array(got: np.ndarray, want: np.ndarray, what: str) -> None:
    got = np.asarray(got)
    assert got.dtype == want.dtype, f"{what}: dtype {got.dtype} != {want.dtype}"
    assert got.shape == want.shape, f"{what}: shape {got.shape} != {want.shape}"
    assert got.tobytes() == want.tobytes(), f"{what}: values differ"


# --------------------------------------------------------------------------- atomic


def test_atomic_write_replaces_only_on_success(tmp_path):
    target = tmp_path / "table.txt"
    target.write_text("old")
    with pytest.raises(RuntimeError, match="boom"), atomic_write(target) as tmp:
        tmp.write_text("half of the new cont")
        assert target.read_text() == "old"  # nothing visible while writing
        raise RuntimeError("boom")
    assert target.read_text() == "old"
    assert temporaries(tmp_path) == []
    with atomic_write(target) as tmp:
        tmp.write_text("new")
    assert target.read_text() == "new"
    assert temporaries(tmp_path) == []


def test_atomic_write_gives_normal_permissions(tmp_path):
    (tmp_path / "plain.txt").write_text("x")
    atomic_write_text(tmp_path / "atomic.txt", "x")
    assert (tmp_path / "atomic.txt").stat().st_mode == (tmp_path / "plain.txt").stat().st_mode


def test_remove_stale_temporaries_keeps_real_files(tmp_path):
    (tmp_path / "a.vtu").write_text("complete")
    stale = tmp_path / f".a.vtu{TEMP_MARKER}0123abcd"
    stale.write_text("half")
    other = tmp_path / f".b.npz{TEMP_MARKER}0123abcd"
    other.write_text("half")
    assert remove_stale_temporaries(tmp_path, "*.vtu") == [stale]
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(["a.vtu", other.name])


def test_atomic_write_needs_existing_directory(tmp_path):
    with pytest.raises(FileNotFoundError, match="missing"):
        atomic_write_text(tmp_path / "missing" / "x.txt", "x")


# --------------------------------------------------------------------------- VTU frames


@pytest.mark.parametrize("d", [2, 3])
def test_frame_round_trip_meshio_pyvista_read_frame(tmp_path, d):
    x, fields = particle_fields(57, d)
    path = write_frame(tmp_path / "f.vtu", x, fields)

    mesh = meshio.read(path)
    assert_same_array(mesh.points, padded(x), "meshio points")
    assert set(mesh.point_data) == set(fields)
    for name, a in fields.items():
        assert_same_array(mesh.point_data[name], padded(a), f"meshio {name}")
    assert [c.type for c in mesh.cells] == ["vertex"]
    np.testing.assert_array_equal(mesh.cells[0].data.ravel(), np.arange(len(x)))

    grid = pyvista.read(path)
    assert grid.n_points == grid.n_cells == len(x)
    assert set(grid.celltypes) == {VTK_VERTEX}
    assert_same_array(np.asarray(grid.points), padded(x), "pyvista points")
    assert set(grid.point_data.keys()) == set(fields)
    for name, a in fields.items():
        assert_same_array(np.asarray(grid.point_data[name]), padded(a), f"pyvista {name}")
    assert grid.point_data["velocity"].shape == (len(x), 3)  # ParaView sees a vector

    points, data = read_frame(path, dim=d)
    assert_same_array(points, x, "read_frame points")
    for name, a in fields.items():
        want = a.astype(np.uint8) if a.dtype == bool else a
        assert_same_array(data[name], want, f"read_frame {name}")


def test_frame_is_binary_zlib_compressed(tmp_path):
    x = np.zeros((5000, 2))
    path = write_frame(tmp_path / "f.vtu", x, {"p": np.ones(5000)})
    root = ET.parse(path).getroot()
    assert root.get("compressor") == "vtkZLibDataCompressor"
    formats = {da.get("format") for da in root.iter("DataArray")}
    assert formats == {"binary"}
    # raw bytes: points (3 doubles), p, connectivity and offsets (int64), types (uint8);
    # uncompressed base64 would be 4/3 of that, this regular data compresses > 5x
    raw = 5000 * (3 * 8 + 8 + 8 + 8 + 1)
    assert path.stat().st_size < raw / 5


def test_read_frame_refuses_to_drop_nonzero_z(tmp_path):
    x, _ = particle_fields(10, 3)
    path = write_frame(tmp_path / "f.vtu", x)
    with pytest.raises(InputError, match="points has non-zero components beyond dim=2"):
        read_frame(path, dim=2)


@pytest.mark.parametrize(
    ("points", "data", "match"),
    [
        (np.zeros((4, 4)), {}, "points must have shape"),
        (np.full((4, 2), np.nan), {}, "points contains a non-finite"),
        (
            np.zeros((4, 2)),
            {"velocity": np.zeros((4, 3))},
            r"point_data\['velocity'\] must have shape",
        ),
        (np.zeros((4, 2)), {"p": np.zeros(5)}, r"point_data\['p'\] must have shape \(4,\)"),
        (np.zeros((4, 2)), {"z": np.zeros(4, complex)}, r"point_data\['z'\] has dtype complex"),
        (np.zeros((4, 2)), {'a"b': np.zeros(4)}, "not allowed in a VTU array name"),
        (np.zeros((4, 2)), {"": np.zeros(4)}, "non-empty strings"),
        (np.zeros((4, 2)), [np.zeros(4)], "point_data must be a mapping"),
    ],
)
def test_write_frame_bad_input_names_the_argument(tmp_path, points, data, match):
    with pytest.raises(InputError, match=match):
        write_frame(tmp_path / "f.vtu", points, data)
    assert list(tmp_path.iterdir()) == []


def test_write_frame_wants_vtu_suffix(tmp_path):
    with pytest.raises(InputError, match=r"path must end in '\.vtu'"):
        write_frame(tmp_path / "f.vtk", np.zeros((3, 2)))


def test_failed_frame_write_keeps_previous_file(tmp_path, monkeypatch):
    x, fields = particle_fields(20, 2)
    path = write_frame(tmp_path / "f.vtu", x, fields)
    before = path.read_bytes()

    def crash(filename, *args, **kwargs):
        Path(filename).write_text("<?xml version=")  # a half-written file
        raise OSError("disk full")

    monkeypatch.setattr(meshio.vtu, "write", crash)
    with pytest.raises(OSError, match="disk full"):
        write_frame(path, x + 1.0, fields)
    assert path.read_bytes() == before
    assert temporaries(tmp_path) == []


# --------------------------------------------------------------------------- PVD series


def pvd_entries(path: Path) -> list[tuple[str, str]]:
    """(timestep, file) attributes, parsed independently of isph.io.read_pvd."""
    root = ET.parse(path).getroot()
    assert (root.tag, root.get("type")) == ("VTKFile", "Collection")
    return [(ds.get("timestep"), ds.get("file")) for ds in root.find("Collection")]


TIMES = [0.0, 0.1, 0.1 + 0.2, 1.0 / 3.0, 0.5]


def write_series(folder: Path, times=TIMES, n0: int = 10, **kwargs) -> FrameWriter:
    writer = FrameWriter(folder, "fluid", **kwargs)
    for k, t in enumerate(times):
        x, fields = particle_fields(n0 + k, 2, seed=k)
        writer.write(t, x, {**fields, "time": np.full(n0 + k, t)})
    return writer


def test_pvd_indexes_frames_with_exact_times(tmp_path):
    writer = write_series(tmp_path)
    assert writer.pvd_path == tmp_path / "fluid.pvd"
    entries = pvd_entries(writer.pvd_path)
    assert [float(t) for t, _ in entries] == TIMES  # exact, including 0.1 + 0.2
    assert [f for _, f in entries] == [f"frames/fluid_{k:06d}.vtu" for k in range(5)]
    for k, (t, f) in enumerate(entries):
        points, data = read_frame(tmp_path / f, dim=2)
        assert_same_array(points, particle_fields(10 + k, 2, seed=k)[0], f"frame {k}")
        assert data["time"][0] == float(t)
    assert [e.time for e in read_pvd(writer.pvd_path)] == TIMES


def test_pvd_series_after_crash_lists_exactly_the_complete_frames(tmp_path):
    with pytest.raises(RuntimeError, match="solver diverged"):
        writer = FrameWriter(tmp_path, "fluid")
        for k, t in enumerate(TIMES):
            if k == 3:
                # killed while writing frame 3 and while rewriting the index
                (tmp_path / "frames" / f".fluid_000003.vtu{TEMP_MARKER}dead").write_text("<?xml")
                (tmp_path / f".fluid.pvd{TEMP_MARKER}dead").write_text("<?xml")
                raise RuntimeError("solver diverged")
            writer.write(t, *particle_fields(10, 2, seed=k))
    entries = pvd_entries(tmp_path / "fluid.pvd")
    assert [float(t) for t, _ in entries] == TIMES[:3]
    assert all((tmp_path / f).is_file() for _, f in entries)

    resumed = FrameWriter(tmp_path, "fluid", resume_time=TIMES[2])
    assert temporaries(tmp_path) == []
    assert resumed.next_index == 3
    resumed.write(TIMES[3], *particle_fields(10, 2, seed=3))
    entries = pvd_entries(tmp_path / "fluid.pvd")
    assert [float(t) for t, _ in entries] == TIMES[:4]
    assert entries[-1][1] == "frames/fluid_000003.vtu"


def test_resume_drops_frames_after_resume_time(tmp_path):
    write_series(tmp_path)  # frames 0..4 at TIMES
    resumed = FrameWriter(tmp_path, "fluid", resume_time=0.2)  # checkpoint at t = 0.2
    assert resumed.series.times == [0.0, 0.1]
    assert sorted(p.name for p in (tmp_path / "frames").iterdir()) == [
        "fluid_000000.vtu",
        "fluid_000001.vtu",
    ]
    with pytest.raises(InputError, match="time must increase strictly"):
        resumed.write(0.1, np.zeros((3, 2)))
    resumed.write(0.25, np.zeros((3, 2)))
    assert [float(t) for t, _ in pvd_entries(tmp_path / "fluid.pvd")] == [0.0, 0.1, 0.25]


def test_new_series_replaces_old_series(tmp_path):
    write_series(tmp_path)
    (tmp_path / "frames" / "notes.txt").write_text("not a frame of the series")
    writer = FrameWriter(tmp_path, "fluid")
    assert pvd_entries(tmp_path / "fluid.pvd") == []
    assert [p.name for p in (tmp_path / "frames").iterdir()] == ["notes.txt"]
    assert writer.next_index == 0


def test_pvd_bad_input(tmp_path):
    series = PVDSeries(tmp_path, "s")
    with pytest.raises(InputError, match=r"vtu_path .* is not an existing file"):
        series.add(0.0, tmp_path / "nope.vtu")
    frame = write_frame(tmp_path / "a.vtu", np.zeros((2, 2)))
    with pytest.raises(InputError, match="time must be finite"):
        series.add(float("nan"), frame)
    series.add(1.0, frame)
    with pytest.raises(InputError, match="time must increase strictly"):
        series.add(1.0, frame)
    assert len(read_pvd(series.path)) == 1
    with pytest.raises(InputError, match="no series to resume"):
        PVDSeries(tmp_path, "other", resume_time=0.0)
    with pytest.raises(InputError, match="name must be"):
        PVDSeries(tmp_path, "a/b")


KILL_CHILD = textwrap.dedent(
    """
    import sys
    import numpy as np
    from isph.io import FrameWriter, save_checkpoint, checkpoint_path
    folder = sys.argv[1]
    n = 20000
    x = np.random.default_rng(0).random((n, 3))
    writer = FrameWriter(folder, "fluid")
    for step in range(10**6):
        writer.write(0.5 * step, x, {"step": np.full(n, step, dtype=np.int64), "v": x})
        save_checkpoint(checkpoint_path(folder, step), {"x": x, "step": np.full(n, step)},
                        {"step": step, "t": 0.5 * step}, keep=2)
    """
)


def run_and_kill(folder: Path, delay: float) -> None:
    """Start a process writing frames + checkpoints, SIGKILL it mid-run."""
    child = subprocess.Popen(
        [sys.executable, "-c", KILL_CHILD, str(folder)],
        cwd=REPO,
        env={**os.environ, "PYTHONPATH": str(REPO)},
    )
    deadline = time.monotonic() + 30
    try:
        while time.monotonic() < deadline and child.poll() is None:
            pvd = folder / "fluid.pvd"
            if pvd.exists() and len(pvd_entries(pvd)) >= 2:
                break
            time.sleep(0.01)
        time.sleep(delay)
    finally:
        child.send_signal(signal.SIGKILL)
        child.wait()
    assert child.returncode == -signal.SIGKILL, "the writer finished or crashed before the kill"


def test_sigkill_mid_write_leaves_valid_series_and_checkpoints(tmp_path):
    caught_mid_write = False
    for attempt, delay in enumerate([0.013, 0.051, 0.097, 0.23]):
        folder = tmp_path / f"run{attempt}"
        run_and_kill(folder, delay)
        caught_mid_write |= bool(temporaries(folder))
        entries = pvd_entries(folder / "fluid.pvd")
        assert len(entries) >= 2
        for k, (t, f) in enumerate(entries):
            assert float(t) == 0.5 * k
            _, data = read_frame(folder / f)
            np.testing.assert_array_equal(data["step"], k)
        # the last frame may be complete on disk but not indexed yet, never the reverse
        on_disk = sorted((folder / "frames").glob("fluid_*.vtu"))
        assert len(on_disk) - len(entries) in (0, 1)

        latest = latest_checkpoint(folder)
        arrays, meta = load_checkpoint(latest)
        np.testing.assert_array_equal(arrays["step"], meta["step"])
        assert meta["step"] in (len(entries) - 2, len(entries) - 1)
        assert len(list_checkpoints(folder)) <= 3  # keep=2, plus one killed before pruning

        resumed = FrameWriter(folder, "fluid", resume_time=meta["t"])
        assert resumed.series.times == [0.5 * k for k in range(meta["step"] + 1)]
        assert temporaries(folder / "frames") == []
        if caught_mid_write:
            break
    assert caught_mid_write, "no kill landed during a write; the test did not test atomicity"


# --------------------------------------------------------------------------- real ParaView


def require_pvbatch() -> str:
    """pvbatch's path; skip without it, except under CI (which installs ParaView): fail."""
    exe = shutil.which("pvbatch")
    if exe is None:
        if "CI" in os.environ:
            pytest.fail(
                "pvbatch is missing: CI must install ParaView (apt-get install -y paraview)"
            )
        pytest.skip("pvbatch (ParaView) is not installed; apt-get install -y paraview")
    return exe


VTK_TYPES = {
    "float": np.float32, "double": np.float64, "signed char": np.int8, "short": np.int16,
    "int": np.int32, "long": np.int64, "long long": np.int64, "unsigned char": np.uint8,
    "unsigned short": np.uint16, "unsigned int": np.uint32, "unsigned long long": np.uint64,
}  # fmt: skip


def paraview_report(pvd: Path) -> dict:
    """Run tests/pvbatch_probe.py on `pvd` with real ParaView; return its JSON report."""
    out = pvd.with_suffix(".json")
    proc = subprocess.run(
        [require_pvbatch(), str(REPO / "tests" / "pvbatch_probe.py"), str(pvd), str(out)],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 0, f"pvbatch failed:\n{proc.stdout}\n{proc.stderr}"
    return json.loads(out.read_text())


def assert_paraview_sees(report: dict, frames: list[tuple[float, np.ndarray, dict]]) -> None:
    assert report["reader"] == "PVDReader"
    assert report["timesteps"] == [t for t, _, _ in frames]
    for seen, (t, x, fields) in zip(report["frames"], frames, strict=True):
        assert seen["data_time"] == t
        assert seen["points"] == seen["cells"] == len(x)
        assert seen["cell_types"] == [VTK_VERTEX]
        assert_same_array(np.array(seen["coordinates"]), padded(x), f"ParaView points at t={t}")
        assert set(seen["arrays"]) == set(fields)
        for name, a in fields.items():
            info = seen["arrays"][name]
            want = padded(a)
            assert np.dtype(VTK_TYPES[info["type"]]) == want.dtype, name
            assert info["components"] == (3 if a.ndim == 2 else 1), name
            assert_same_array(np.array(info["values"], dtype=want.dtype), want, f"{name} t={t}")


def test_paraview_opens_series(tmp_path):
    require_pvbatch()
    times = [0.0, 0.1 + 0.2, 0.75, 2.5]
    frames = []
    writer = FrameWriter(tmp_path, "fluid")
    for k, t in enumerate(times):
        x, fields = particle_fields(30 + 7 * k, 2, seed=k)
        writer.write(t, x, fields)
        frames.append((t, x, fields))
    assert_paraview_sees(paraview_report(writer.pvd_path), frames)


def test_paraview_opens_crashed_then_resumed_series(tmp_path):
    require_pvbatch()
    frames = []
    writer = FrameWriter(tmp_path, "fluid")
    for k, t in enumerate([0.0, 0.5, 1.0, 1.5]):
        x, fields = particle_fields(12, 3, seed=k)
        writer.write(t, x, fields)
        frames.append((t, x, fields))
    (tmp_path / "frames" / f".fluid_000004.vtu{TEMP_MARKER}dead").write_text("<?xml")
    writer = FrameWriter(tmp_path, "fluid", resume_time=1.0)  # drops t = 1.5
    frames = frames[:3]
    for k, t in enumerate([1.25, 2.0], start=10):
        x, fields = particle_fields(15, 3, seed=k)
        writer.write(t, x, fields)
        frames.append((t, x, fields))
    assert_paraview_sees(paraview_report(writer.pvd_path), frames)


# --------------------------------------------------------------------------- checkpoints


def state_arrays() -> dict[str, np.ndarray]:
    rng = np.random.default_rng(7)
    special = np.array([0.0, -0.0, np.inf, -np.inf, 5e-324, np.finfo(float).max, 0.1 + 0.2])
    nan_payload = np.array([0x7FF8000000000123], dtype=np.uint64).view(np.float64)
    return {
        "x": rng.standard_normal((1000, 2)),
        "special": np.concatenate([special, nan_payload]),
        "p": rng.standard_normal(1000).astype(">f8"),  # big-endian stays big-endian
        "kind": rng.integers(0, 3, 1000).astype(np.int8),
        "free_surface": rng.random(1000) < 0.5,
        "empty": np.zeros((0, 3)),
        "scalar": np.array(3.5),
    }


META = {
    "step": 42,
    "t": 0.1 + 0.2,
    "dt": 1e-300,
    "scene": {"name": "dam break", "domain": [[0, 4], [0, 2]], "kernel": "quartic", "nu": 1e-6},
    "note": "éta ≠ eta",
}


def test_checkpoint_round_trip_is_bit_exact(tmp_path):
    arrays = state_arrays()
    meta = {**META, "step": np.int64(42), "h": np.float64(0.02), "tuple": (1, 2)}
    path = save_checkpoint(tmp_path / "c.npz", arrays, meta)
    got, got_meta = load_checkpoint(path)
    assert set(got) == set(arrays)
    for name, a in arrays.items():
        assert_same_array(got[name], a, name)
    assert got_meta == {**META, "h": 0.02, "tuple": [1, 2]}
    assert type(got_meta["step"]) is int


def test_failed_checkpoint_save_keeps_previous(tmp_path, monkeypatch):
    arrays = state_arrays()
    old = save_checkpoint(checkpoint_path(tmp_path, 1), arrays, {**META, "step": 1}, keep=1)
    calls = []

    def crash_after_two_arrays(fp, array, *args, **kwargs):
        calls.append(1)
        if len(calls) > 2:
            raise OSError("disk full")
        return write_array(fp, array, *args, **kwargs)

    write_array = np.lib.format.write_array
    monkeypatch.setattr(np.lib.format, "write_array", crash_after_two_arrays)
    for target in (old, checkpoint_path(tmp_path, 2)):  # same file, then the next one
        calls.clear()
        with pytest.raises(OSError, match="disk full"):
            save_checkpoint(target, {**arrays, "x": arrays["x"] + 1}, {**META, "step": 2}, keep=1)
        assert temporaries(tmp_path) == []
        assert latest_checkpoint(tmp_path) == old  # keep=1 deleted nothing
        got, meta = load_checkpoint(old)
        assert meta["step"] == 1
        assert_same_array(got["x"], arrays["x"], "x after failed save")


def test_latest_checkpoint_by_step_not_name(tmp_path):
    assert latest_checkpoint(tmp_path / "missing") is None
    assert latest_checkpoint(tmp_path) is None
    for name, step in [("b.npz", 5), ("a.npz", 20), ("c.npz", 10)]:
        save_checkpoint(tmp_path / name, {"x": np.full(3, step)}, {"step": step})
    np.savez(tmp_path / "unrelated.npz", y=np.zeros(2))
    with pytest.warns(UserWarning, match="unrelated.npz"):
        assert latest_checkpoint(tmp_path) == tmp_path / "a.npz"


def test_checkpoint_retention(tmp_path):
    for step in range(10):
        save_checkpoint(
            checkpoint_path(tmp_path, step), {"x": np.full(2, step)}, {"step": step}, keep=3
        )
        kept = [s for s, _ in list_checkpoints(tmp_path)]
        assert kept == list(range(max(0, step - 2), step + 1))
    # a run resumed from step 8 saves step 9 again: the abandoned step 9 is replaced
    # and nothing newer than the current step survives
    save_checkpoint(checkpoint_path(tmp_path, 8), {"x": np.full(2, -8)}, {"step": 8}, keep=2)
    assert [s for s, _ in list_checkpoints(tmp_path)] == [7, 8]
    assert load_checkpoint(latest_checkpoint(tmp_path))[0]["x"][0] == -8


@pytest.mark.parametrize(
    ("arrays", "meta", "kwargs", "match"),
    [
        ({"x": np.zeros(2)}, {"t": 0.0}, {}, r"meta\['step'\] must be an integer"),
        ({"x": np.zeros(2)}, {"step": 1.0}, {}, r"meta\['step'\] must be an integer"),
        ({"x": np.zeros(2)}, {"step": 1, "x0": np.zeros(3)}, {}, r"meta\['x0'\] cannot be stored"),
        ({"x": np.zeros(2)}, {"step": 1, "f": print}, {}, r"meta\['f'\] cannot be stored"),
        ({"x": np.array([None])}, {"step": 1}, {}, r"arrays\['x'\] has dtype object"),
        ({"__meta__": np.zeros(2)}, {"step": 1}, {}, "arrays key '__meta__'"),
        ({"a b": np.zeros(2)}, {"step": 1}, {}, "arrays key 'a b'"),
        ({"x": np.zeros(2)}, {"step": 1}, {"keep": 0}, "keep must be an integer >= 1"),
    ],
)
def test_save_checkpoint_bad_input(tmp_path, arrays, meta, kwargs, match):
    with pytest.raises(InputError, match=match):
        save_checkpoint(tmp_path / "c.npz", arrays, meta, **kwargs)
    assert list(tmp_path.iterdir()) == []


def test_load_checkpoint_bad_input(tmp_path):
    with pytest.raises(InputError, match="does not exist"):
        load_checkpoint(tmp_path / "none.npz")
    np.savez(tmp_path / "plain.npz", x=np.zeros(2))
    with pytest.raises(InputError, match="not an isph checkpoint"):
        load_checkpoint(tmp_path / "plain.npz")
    (tmp_path / "junk.npz").write_bytes(b"not a zip")
    with pytest.raises(InputError, match="cannot read checkpoint"):
        load_checkpoint(tmp_path / "junk.npz")
    with pytest.raises(InputError, match=r"path must end in '\.npz'"):
        save_checkpoint(tmp_path / "c.npy", {}, {"step": 0})


# --------------------------------------------------------------------------- CSV


def test_csv_round_trip_exact_and_readable_by_numpy(tmp_path):
    rng = np.random.default_rng(3)
    t = np.concatenate([[0.1 + 0.2, 5e-324, -0.0, 1e300], rng.standard_normal(20)])
    cols = {"t": t, "step": np.arange(24), "surface": t > 0}
    path = write_csv(tmp_path / "probe.csv", cols)
    got = read_csv(path)
    assert_same_array(got["t"], t, "t")
    assert_same_array(got["step"], np.arange(24, dtype=np.int64), "step")
    assert_same_array(got["surface"], (t > 0).astype(np.int64), "surface")
    independent = np.loadtxt(path, delimiter=",", skiprows=1)
    assert_same_array(independent[:, 0], t, "np.loadtxt t")
    assert path.read_text().splitlines()[0] == "t,step,surface"


def test_csv_append(tmp_path):
    path = tmp_path / "probe.csv"
    append_csv(path, {"t": [0.0, 0.5], "name": ["a", "b,c"]})
    append_csv(path, {"t": [1.0], "name": ["d"]})
    got = read_csv(path)
    assert got["t"].tolist() == [0.0, 0.5, 1.0]
    assert got["name"].tolist() == ["a", "b,c", "d"]
    with pytest.raises(InputError, match=r"columns \['name', 't'\] do not match the header"):
        append_csv(path, {"name": ["e"], "t": [2.0]})
    assert read_csv(path)["t"].tolist() == [0.0, 0.5, 1.0]


@pytest.mark.parametrize(
    ("columns", "match"),
    [
        ({}, "non-empty dict"),
        ({"t": np.zeros((2, 2))}, r"columns\['t'\] must be 1-D"),
        ({"t": np.zeros(2), "p": np.zeros(3)}, "same length; got t: 2, p: 3"),
        ({"t": np.array([None, 1])}, r"columns\['t'\] must hold numbers or strings"),
    ],
)
def test_write_csv_bad_input(tmp_path, columns, match):
    with pytest.raises(InputError, match=match):
        write_csv(tmp_path / "x.csv", columns)
