"""Effects: only what a scene names is built and called."""

from __future__ import annotations

import dataclasses
import warnings

import numpy as np
import pytest

from isph.apps.scenes import cavity as cav
from isph.apps.scenes import dam_break as dam
from isph.apps.scenes import hydrostatic as hy
from isph.apps.scenes import poiseuille as po
from isph.apps.scenes import taylor_green as tg
from isph.errors import InputError
from isph.flow.physics import PHYSICS, Physics
from isph.flow.physics.base import HOOKS
from isph.flow.projection.state import StepState
from isph.flow.projection.step import projection_form, step_operators
from isph.flow.simulation import Simulation


def tiny_scenes() -> dict:
    """The scene of every case script, at a tiny resolution."""
    return {
        "lid_driven_cavity": cav.make_scene(12, 100.0, 1.0),
        "lid_driven_cavity_lagrangian": cav.make_scene(12, 100.0, 1.0, frame="lagrangian"),
        "taylor_green": tg.make_scene(16, 100.0, 1.0),
        "poiseuille": po.make_scene(16, 1.0),
        "hydrostatic": hy.make_scene(10, 1.0),
        "hydrostatic_3d": hy.make_scene(5, 1.0, dim=3),
        "dam_break": dam.make_scene(8, 1.0),
    }


SCENES = tiny_scenes()


@pytest.mark.parametrize("name", SCENES)
def test_active_terms_are_exactly_the_named_ones(name: str) -> None:
    scene = SCENES[name]
    sim = Simulation(scene)
    assert sim.active_effects() == list(scene.effects)
    built = {type(t) for t in sim.physics.terms.values()}
    assert built == {PHYSICS.get(n) for n in scene.effects}


def _spy_or_trap(monkeypatch, named: set[type]) -> dict:
    """Make every hook of an unnamed term raise, and count the calls of named terms."""
    calls: dict[str, int] = {}
    for name in PHYSICS.names():
        cls = PHYSICS.get(name)
        for hook in cls.HOOKS:
            original = getattr(cls, hook, None)
            if original is None or not callable(original):
                continue
            if cls in named:

                def spy(self, *a, _orig=original, _key=f"{cls.__name__}.{hook}", **k):
                    calls[_key] = calls.get(_key, 0) + 1
                    return _orig(self, *a, **k)

                monkeypatch.setattr(cls, hook, spy)
            else:

                def trap(self, *a, _key=f"{cls.__name__}.{hook}", **k):
                    raise AssertionError(f"{_key} was called, but the scene does not name it")

                monkeypatch.setattr(cls, hook, trap)
    return calls


def _name_of(scene, cls) -> str:
    return next(n for n in scene.effects if PHYSICS.get(n) is cls)


@pytest.mark.parametrize("name", SCENES)
def test_unnamed_terms_are_never_called(name: str, monkeypatch) -> None:
    scene = SCENES[name]
    named = {PHYSICS.get(n) for n in scene.effects}
    calls = _spy_or_trap(monkeypatch, named)
    sim = Simulation(scene)
    for _ in range(2):
        sim.step()
    # every named term's step hooks ran (dt_limit / periodic_axes run every step too)
    for cls in named:
        for hook in cls.HOOKS:
            if not sim.physics.asks(sim.physics.get(_name_of(scene, cls)), hook):
                # the hook needs another that no term of the scene provides: never asked
                assert calls.get(f"{cls.__name__}.{hook}", 0) == 0
                continue
            if callable(getattr(cls, hook, None)):
                assert calls.get(f"{cls.__name__}.{hook}", 0) > 0, (
                    f"{cls.__name__}.{hook} never ran"
                )


@pytest.mark.parametrize("name", SCENES)
def test_wall_particles_are_the_layers_behind_the_walls(name: str) -> None:
    """Every wall face has scene.wall_layers lattice layers behind it, each particle
    carrying its wall's index and outward normal; a scene without walls has none."""
    from isph.geometry import SIDES, side_axis
    from isph.particles import WALL

    scene = SCENES[name]
    ps = Simulation(scene).particles
    wall = ps.kind == WALL
    assert wall.any() == bool(scene.walls)
    for k, side in enumerate(SIDES[: 2 * scene.dim]):
        on = wall & (ps.wall == k)
        assert on.any() == (side in scene.walls)
        if not on.any():
            continue
        a, sgn = side_axis(side)
        face = scene.hi[a] if sgn > 0 else scene.lo[a]
        depth = sgn * (ps.x[on, a] - face)  # beyond the face
        assert depth.min() > 0 and depth.max() < scene.wall_layers * scene.dx
        layers = np.unique(np.round(depth / scene.dx - 0.5, 6))
        assert np.array_equal(layers, np.arange(scene.wall_layers))
        assert np.all(ps.normal[on, a] == sgn)


def test_every_term_provides_the_hooks_it_overrides_and_documents_its_formula() -> None:
    """A term's hooks are the Term methods it overrides (HOOKS is derived from them);
    asking a hook of a term that does not provide it names the term and the hook."""
    from isph.flow.physics.base import Term

    for name in PHYSICS.names():
        cls = PHYSICS.get(name)
        assert cls.HOOKS, name
        assert set(cls.HOOKS) == {h for h in HOOKS if h in vars(cls)}, name
        assert cls.__doc__ and len(cls.__doc__) > 80, f"{name} lacks its formula/reference"
    assert "set_wall_velocity" in PHYSICS.get("moving_walls").HOOKS  # called before step 1
    assert PHYSICS.get("eulerian").HOOKS == ("acceleration", "dt_limit", "fixed_frame")

    class Quiet(Term):
        NAME = "quiet"
        __doc__ = "x" * 100

        def dt_limit(self, scene, ps) -> float:
            return 1.0

    assert Quiet.HOOKS == ("dt_limit",)
    term = Quiet(SCENES["poiseuille"])
    with pytest.raises(NotImplementedError, match="'quiet' does not provide the hook 'shift'"):
        term.shift(None)


def test_term_parameters_are_validated() -> None:
    scene = SCENES["poiseuille"]
    with pytest.raises(InputError, match=r"effect 'viscosity': unknown parameter 'mu'; valid: nu"):
        PHYSICS.get("viscosity").check({"mu": 1.0}, scene)
    with pytest.raises(InputError, match=r"needs parameter 'g'"):
        PHYSICS.get("gravity").check({}, scene)
    ok = PHYSICS.get("shifting").check({}, scene)
    assert ok["kind"] == "lind" and ok["A"] == 2.0


def test_physics_periodic_axes() -> None:
    p = Physics(SCENES["poiseuille"])
    np.testing.assert_array_equal(p.periodic_axes(2), [True, False])
    assert not Physics(SCENES["hydrostatic"]).periodic_axes(2).any()


def _viscous_operator(name: str, jitter: float, field=None, n: int = 24) -> tuple:
    """(nu Lap u from the operator `name`, exact nu Lap u, interior mask, u) on a free
    n x n block, nu = 0.5; by default u = (x^2 + 3xy, y^2 - x), nu Lap u = (1, 1)."""
    from isph.flow.physics.viscosity import OPERATORS
    from isph.flow.projection.context import StepContext
    from isph.flow.scene import FluidBlock, Scene
    from isph.kernels import get_kernel
    from isph.neighbours import find_neighbours

    block = FluidBlock((0.0, 0.0), (1.0, 1.0))
    scene = Scene(name="block", dim=2, dx=1 / n, domain=(block.lo, block.hi), fluid=[block],
                  effects={"viscosity": {"nu": 0.5}})  # fmt: skip
    ps = Simulation(scene).particles
    ps.x += jitter * scene.dx * np.random.default_rng(3).uniform(-1, 1, ps.x.shape)
    x, y = ps.x.T
    u = np.c_[x**2 + 3 * x * y, y**2 - x] if field is None else field(ps.x)
    nl = find_neighbours(ps.x, scene.h, support=get_kernel(scene.kernel).support)
    zero = np.zeros_like(u)
    ctx = StepContext(scene, ps, 0.0, 0.0, nl, zero, zero, u)
    reach = get_kernel(scene.kernel).support * scene.h
    inner = np.all((ps.x > reach) & (ps.x < 1.0 - reach), axis=1)
    return OPERATORS[name](ctx, u, 0.5), np.full_like(u, 1.0), inner, u


@pytest.mark.parametrize("jitter", [0.0, 0.25])
def test_consistent_viscosity_is_exact_for_quadratics(jitter: float) -> None:
    lap, exact, inner, _ = _viscous_operator("consistent", jitter)
    assert np.abs(lap[inner] - exact[inner]).max() < 1e-9


def test_morris_misses_by_the_lattice_moment_on_a_lattice() -> None:
    # a fixed relative error that refinement at a fixed h / dx keeps (0.967 at 1.3 dx)
    lap, exact, inner, _ = _viscous_operator("morris", 0.0)
    ratio = lap[inner] / exact[inner]
    assert np.ptp(ratio) < 1e-9 and 0.95 < ratio.mean() < 0.99


def test_on_disordered_particles_only_the_consistent_viscosity_converges() -> None:
    """u = (sin 2x cos 2y, -cos 2x sin 2y), nu Lap u = -4 u (nu = 0.5), on particles
    jittered by 0.2 dx.  Halving dx (h / dx fixed): Morris's relative error grows
    (1.35 -> 2.76 measured: its weights are a moment of the arrangement, which a fixed
    relative jitter keeps; 0.033 on the lattice), the least-squares one falls
    (0.0039 -> 0.0018), which is why the cavity, whose moving particles are never a
    lattice, names the least-squares operator."""

    def field(x: np.ndarray) -> np.ndarray:
        s, c = np.sin(2 * x), np.cos(2 * x)
        return np.c_[s[:, 0] * c[:, 1], -c[:, 0] * s[:, 1]]

    def error(name: str, n: int) -> float:
        lap, _, inner, u = _viscous_operator(name, 0.2, field, n)
        return float(np.linalg.norm(lap[inner] + 4.0 * u[inner]) / np.linalg.norm(4.0 * u[inner]))

    morris, consistent = [[error(name, n) for n in (24, 48)] for name in ("morris", "consistent")]
    assert morris[1] > morris[0] > 0.5, morris
    assert consistent[0] < 0.01 and consistent[0] / consistent[1] > 1.8, consistent


def _beside_walls(nx: int, monkeypatch) -> dict[str, float]:
    """RMS error over max abs(Lap u) of the least-squares viscous operator with the
    step's no-slip ghost velocities, u = (16 x (1 - x) y (1 - y), 0) (zero on the walls,
    at rest), on the cavity's particles jittered by 0.2 dx: from one spacing off the
    walls inward, in the first layer along the walls, and in the corners."""
    from isph.flow.physics import viscosity as visc

    sim = Simulation(cav.make_scene(nx, 100.0, 1.0, frame="lagrangian"))
    ps, dx = sim.particles, sim.scene.dx
    fluid = ps.kind == 0
    ps.x[fluid] += 0.2 * dx * np.random.default_rng(5).uniform(-1, 1, (fluid.sum(), 2))
    seen, accelerate = {}, visc.Viscosity.acceleration

    def grab(self, ctx):  # the step's context (neighbours, ghost fits) and positions
        seen["ctx"], seen["x"] = ctx, ctx.particles.x.copy()
        return accelerate(self, ctx)

    monkeypatch.setattr(visc.Viscosity, "acceleration", grab)
    sim.step()
    ctx, (x, y) = seen["ctx"], seen["x"].T
    u = np.zeros_like(seen["x"])
    u[ctx.fluid, 0] = 16 * (x * (1 - x) * y * (1 - y))[ctx.fluid]
    error = np.abs(visc.OPERATORS["consistent"](ctx, ctx.mirrored(u), 1.0)[:, 0]
                   + 32 * (x * (1 - x) + y * (1 - y))) / 16  # fmt: skip
    layer = np.minimum.reduce([x, 1 - x, y, 1 - y]) / dx
    corner = np.maximum(np.minimum(x, 1 - x), np.minimum(y, 1 - y)) / dx < 3
    bands = {"inside": layer >= 1, "first layer": (layer < 1) & ~corner,
             "corners": (layer < 1) & corner}  # fmt: skip
    return {k: float(np.sqrt(np.mean(error[ctx.fluid & m] ** 2))) for k, m in bands.items()}


def test_beside_no_slip_walls_the_least_squares_viscosity_converges(monkeypatch) -> None:
    """Measured: inside 0.0038 -> 0.0018, first layer 0.0116 -> 0.0068 (nx 24 -> 48),
    corners 0.08 -> 0.07 (the lid's corners are singular anyway); on the Re 1000 run's
    own particles Morris's sum is 7-16 % off there and 2-3 % weak (docs/accuracy.md)."""
    coarse, fine = _beside_walls(24, monkeypatch), _beside_walls(48, monkeypatch)
    assert coarse["inside"] < 0.006 and fine["inside"] < 0.6 * coarse["inside"], (coarse, fine)
    assert coarse["first layer"] < 0.02, coarse
    assert fine["first layer"] < 0.75 * coarse["first layer"], (coarse, fine)
    assert fine["corners"] < 0.15, fine


def test_viscosity_auto_takes_morris_only_with_shifting() -> None:
    tg, po = SCENES["taylor_green"], SCENES["poiseuille"]
    assert Physics(tg).get("viscosity").operator == "morris"
    assert Physics(po).get("viscosity").operator == "consistent"


def _lattice_shifted(factor: float, steps: int) -> float:
    """rms displacement from a periodic lattice after `steps` Fickian shifts
    x <- x - D grad C with D = factor * monotone_limit h^2, from a 1e-4 dx random start."""
    from isph.flow.physics.shifting import monotone_limit
    from isph.neighbours import find_neighbours
    from isph.operators import kernel_sums

    m, dx, hf = 16, 1.0 / 16, 1.3
    h = hf * dx
    g = (np.arange(m) + 0.5) * dx
    lattice = np.stack(np.meshgrid(g, g, indexing="ij"), -1).reshape(-1, 2)
    x = lattice + 1e-4 * dx * np.random.default_rng(1).standard_normal(lattice.shape)
    D = factor * monotone_limit("quartic", 2, hf) * h * h
    box = (np.zeros(2), np.ones(2))
    for _ in range(steps):
        nl = find_neighbours(x, h, support=2.0, periodic=[True, True], box=box)
        grad_c, _ = kernel_sums(nl, dx * dx, "quartic")
        x = np.mod(x - D * grad_c, 1.0)
    d = np.mod(x - lattice + 0.5 * dx, dx) - 0.5 * dx  # displacement from the nearest site
    d -= d.mean(axis=0)  # a uniform translation is no disorder
    return float(np.sqrt((d**2).sum(axis=1).mean()))


def test_shifting_limit_is_where_the_lattice_modes_stop_decaying() -> None:
    """monotone_limit from the linearised symbol, checked on the nonlinear kernel sums:
    below twice the limit every mode of a perturbed lattice decays, above it one grows."""
    start = _lattice_shifted(0.0, 0)
    assert _lattice_shifted(1.0, 60) < 0.2 * start  # the monotone limit
    assert _lattice_shifted(1.9, 60) < 0.2 * start  # just below the stability limit (2x)
    assert _lattice_shifted(2.1, 60) > 10 * start  # just above it: particle-scale growth


def test_shifting_coefficient_is_capped_by_the_limit() -> None:
    from isph.flow.physics.shifting import LIMITS, monotone_limit
    from isph.flow.projection.context import StepContext
    from isph.flow.projection.step import _neighbours

    assert monotone_limit("quartic", 2, 1.3) == pytest.approx(0.389, abs=0.002)
    assert monotone_limit("quartic", 3, 1.3) == pytest.approx(0.388, abs=0.002)
    shifts = {}
    for limit in LIMITS:
        scene = tg.make_scene(16, 100.0, 1.0)
        scene.effects["shifting"] = {"A": 6.0, "max_shift": 0.5, "speed": "max", "limit": limit}
        sim = Simulation(scene)
        ps = sim.particles
        nl = _neighbours(ps, scene, np.array([True, True]))
        ctx = StepContext(scene, ps, 0.0, 0.25 * scene.h, nl, np.zeros_like(ps.v),
                          np.zeros_like(ps.v), ps.v.copy())  # fmt: skip
        grad_c, _ = ctx.kernel_sums()
        dr = sim.physics.get("shifting").shift(ctx)
        f = ps.fluid
        # dr = -D grad C with one D for every particle ("max" speed): read D back
        shifts[limit] = float(np.median(-dr[f, 0] / grad_c[f, 0]) / scene.h**2)
    speed = float(np.linalg.norm(sim.particles.v, axis=1).max())
    uncapped = 6.0 * speed * 0.25
    assert shifts["none"] == pytest.approx(uncapped, rel=1e-6)
    assert shifts["stable"] == pytest.approx(min(uncapped, 2 * 0.3895), rel=1e-3)
    assert shifts["monotone"] == pytest.approx(min(uncapped, 0.3895), rel=1e-3)


def test_shifting_dt_limit_keeps_the_coefficient_below_the_cap() -> None:
    """limit = "dt": the step is limited to cap / (A h U_max), so that Lind's
    D = A h U dt stays at or below the cap and the shifting per unit time is A h U."""
    from isph.flow.physics.shifting import monotone_limit
    from isph.flow.projection.step import time_step

    scene = cav.make_scene(12, 100.0, 1.0)
    scene.effects["shifting"] = {"A": 8.0, "limit": "dt"}
    scene.time.cfl = 0.2
    sim = Simulation(scene)
    ps = sim.particles
    assert time_step(ps, scene, sim.physics) == pytest.approx(0.2 * scene.h)  # fluid at rest
    ps.v[ps.fluid] = (0.5, 0.0)  # the fluid's speed sets D (the lid's, 1, sets the cfl)
    cap = 2.0 * monotone_limit(scene.kernel, 2, scene.h_factor) * scene.h**2
    dt = time_step(ps, scene, sim.physics)
    assert dt == pytest.approx(cap / (8.0 * scene.h * 0.5), rel=1e-12)
    assert dt < 0.2 * scene.h  # tighter than the cfl here
    assert 8.0 * scene.h * 0.5 * dt <= cap * (1 + 1e-12)
    # "stable" (the default) caps D instead and leaves dt to the cfl
    scene.effects["shifting"]["limit"] = "stable"
    sim = Simulation(scene)
    sim.particles.v[sim.particles.fluid] = (0.5, 0.0)
    assert time_step(sim.particles, scene, sim.physics) == pytest.approx(0.2 * scene.h)


@pytest.mark.parametrize("dim", [2, 3])
def test_the_surface_level_is_tangent_to_every_wall_beside_it(dim: int) -> None:
    """A tank at rest: the detected normals of the surface particles beside the walls
    tilt away from them (grad C sees the walls above the water), the level normals
    are exactly vertical, also beside the edge of two walls in 3D (removing only the
    summed wall normal left them at z = 0.9955 there)."""
    from isph.flow.projection import step_operators

    sim = Simulation(hy.make_scene(5, 1.0, dim=dim))
    ctx, _, _ = step_operators(sim.particles, sim.scene, sim.physics, 0.0, 1e-3,
                               sim.step_state)  # fmt: skip
    surface = sim.physics.surface(ctx)
    on = surface.mask
    up = np.eye(dim)[-1]
    assert on.sum() == 5 ** (dim - 1)
    assert np.abs(surface.normals[on] - up).max() > 0.1
    np.testing.assert_allclose(surface.level_normals[on], np.tile(up, (on.sum(), 1)),
                               atol=1e-12)  # fmt: skip


def test_a_scene_naming_body_force_runs_as_one_naming_gravity() -> None:
    """`body_force` is the gravity term under its other name: the step's questions go
    to what the terms provide, so the alias changes nothing (the projection form, a
    resting tank's steps bitwise)."""
    scene = hy.make_scene(8)
    assert "gravity" in scene.effects
    alias = dataclasses.replace(
        scene,
        effects={("body_force" if k == "gravity" else k): v for k, v in scene.effects.items()},
    )
    a, b = Simulation(scene), Simulation(alias)
    assert "body_force" in b.physics and "gravity" not in b.physics
    assert projection_form(scene, a.physics) == "incremental"
    assert projection_form(alias, b.physics) == "incremental"
    for _ in range(5):
        a.step()
        b.step()
    np.testing.assert_array_equal(a.particles.x, b.particles.x)
    np.testing.assert_array_equal(a.particles.v, b.particles.v)


def test_terms_ask_what_the_others_provide_not_their_names(monkeypatch) -> None:
    """Viscosity's "auto" operator follows whatever term shifts, the density relaxation
    refuses whatever term fixes the frame, and the viscosity the forces and the Eulerian
    limit read is the terms' own: under other names (aliases registered for the test)
    each answers as under its own.  Before, each of them tested a scene name."""
    from isph.flow.physics.eulerian import Eulerian
    from isph.flow.physics.shifting import Shifting

    items = dict(PHYSICS._items)
    monkeypatch.setattr(PHYSICS, "_items", {**items, "smoothing": Shifting, "fixed": Eulerian})
    base = SCENES["lid_driven_cavity"]
    viscous = {"viscosity": {"nu": 0.01}}
    for shift in ("shifting", "smoothing"):
        physics = Physics(dataclasses.replace(base, effects={**viscous, shift: {}}))
        assert physics.get("viscosity").operator == "morris"
        assert physics.viscosity == 0.01
    assert Physics(dataclasses.replace(base, effects=viscous)).get("viscosity").operator == (
        "consistent"
    )
    for frame in ("eulerian", "fixed"):
        with pytest.raises(InputError, match=f"names '{frame}'"):
            Physics(dataclasses.replace(base, effects={frame: {}, "density_relaxation": {}}))
        physics = Physics(dataclasses.replace(base, effects={**viscous, frame: {}}))
        eulerian = physics.get(frame)
        ps = Simulation(dataclasses.replace(base, effects=viscous)).particles
        ps.v[:] = 2.0
        assert eulerian.dt_limit(base, ps) == pytest.approx(0.01 / 8.0)
    assert Physics(dataclasses.replace(base, effects={})).viscosity == 0.0


def test_xu_shifting_is_still_on_a_lattice_and_pushes_a_displaced_particle_back() -> None:
    """Xu et al.'s shift sum_j r_ij / r^3 vanishes by symmetry on a periodic lattice
    (the self pair contributes nothing, without a division by zero) and, for a
    particle moved towards a neighbour, points back."""
    scene = tg.make_scene(10, 100.0, 1e9)
    scene = dataclasses.replace(
        scene, effects={**scene.effects, "shifting": {"kind": "xu", "max_shift": 0.25}}
    )
    sim = Simulation(scene)
    ps, dx = sim.particles, scene.dx
    ps.x[:] = (np.floor(ps.x / dx) + 0.5) * dx  # the lattice under the +-dx/20 perturbation

    def shift() -> np.ndarray:
        ctx = step_operators(ps, scene, sim.physics, 0.0, 1e-3, StepState())[0]
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            return sim.physics.get("shifting").shift(ctx)

    assert np.abs(shift()).max() <= 1e-12 * dx
    ps.x[0, 0] += 0.2 * dx
    dr = shift()
    assert dr[0, 0] < -1e-6 * dx and abs(dr[0, 1]) <= 1e-9 * dx


def _shifted_tank(shifts: int) -> tuple[float, float]:
    """A jittered tank's fluid shifted `shifts` times in place (no flow, the cap's D):
    (rise of its mean height in dx, rms |grad C| over the fluid after / before)."""
    from isph.flow.projection import step_operators

    scene = hy.make_scene(16, 1.0)
    scene.effects["shifting"] = {"A": 10.0, "max_shift": 0.25}
    sim = Simulation(scene)
    ps, f = sim.particles, sim.particles.fluid
    ps.x[f] += np.random.default_rng(0).uniform(-0.2, 0.2, ps.x[f].shape) * scene.dx
    ps.x[f, 0] = np.clip(ps.x[f, 0], 0.3 * scene.dx, hy.WIDTH - 0.3 * scene.dx)
    ps.x[f, 1] = np.maximum(ps.x[f, 1], 0.3 * scene.dx)
    ps.v[f] = (1.0, 0.0)  # sets D (the shift only reads the speed)
    y0 = ps.x[f, 1].mean()
    rms = []
    for _ in range(shifts + 1):
        ctx, _, _ = step_operators(ps, scene, sim.physics, 0.0, 0.2 * scene.h, sim.step_state)
        surface = sim.physics.surface(ctx)
        ctx.surface_mask, ctx.surface_normals = surface.mask, surface.normals
        inner = f & ~ctx.near_surface()
        rms.append(float(np.sqrt(np.mean(np.sum(ctx.kernel_sums()[0][inner] ** 2, axis=1)))))
        ps.x += sim.physics.get("shifting").shift(ctx)
    return (ps.x[f, 1].mean() - y0) / scene.dx, rms[-2] / rms[0]


def test_shifting_does_not_swell_the_fluid_beneath_a_free_surface() -> None:
    """Forty shifts of a jittered tank: the band beneath the surface (particles with a
    surface particle in their support, their supports cut) is kept tangential to the
    surface around it, so the fluid's mean height stays (+0.0012 dx; kept tangential
    on the surface particles alone it rose 0.057 dx, the dam break's fluid thinning
    to C = 0.971 C_0 and gaining 3.3 % of its energy by T = 2.3), while the interior
    is still evened out."""
    rise, evened = _shifted_tank(40)
    assert abs(rise) < 0.005
    assert evened < 0.5
