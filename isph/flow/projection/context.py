"""What the physics terms of a step see: :class:`StepContext`."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ...neighbours import NeighbourList
from ...operators import apply_weights, kernel_gradient_factor, kernel_sums, least_squares_weights
from ...particles import FLUID, WALL, ParticleSet
from ..scene import Scene
from ..walls import ghost_velocities
from .galerkin import difference_gradient
from .pressure_space import PressureSpace
from .weights import MIN_NEIGHBOURS, first_moments

__all__ = ["StepContext"]


@dataclass
class StepContext:
    """What the physics terms of one step see (every array over all particles).

    ``u`` holds the velocities at t^n (wall particles: the wall velocity at t^n);
    the particle set's wall velocities are already those of t^{n+1}.
    """

    scene: Scene
    particles: ParticleSet
    t: float
    dt: float
    nl: NeighbourList
    wall_acceleration: np.ndarray
    wall_displacement: np.ndarray
    u: np.ndarray
    kgf: np.ndarray | None = None
    weights: np.ndarray | None = None
    space: PressureSpace | None = None
    surface_mask: np.ndarray | None = None
    surface_normals: np.ndarray | None = None
    #: the scene's solids where they are at t (moving ones placed by their motion)
    solids: list = field(default_factory=list)
    _sums: tuple[np.ndarray, np.ndarray] | None = None
    _grad_u: np.ndarray | None = None
    _moments: np.ndarray | None = None
    _ls: tuple[np.ndarray, np.ndarray] | None = None
    _surface_count: np.ndarray | None = None

    @classmethod
    def start(
        cls, scene: Scene, particles: ParticleSet, t: float, dt: float,
        nl: NeighbourList | None, u: np.ndarray | None = None,
    ) -> StepContext:  # fmt: skip
        """The context at the start of a step: no wall acceleration or displacement
        yet (the wall terms set them), u the particles' velocities (a copy) unless
        given."""
        zero = np.zeros_like(particles.v)
        return cls(scene, particles, t, dt, nl, zero, zero.copy(),
                   particles.v.copy() if u is None else u)  # fmt: skip

    @property
    def dim(self) -> int:
        return self.particles.dim

    @property
    def fluid(self) -> np.ndarray:
        return self.particles.kind == FLUID

    @property
    def wall(self) -> np.ndarray:
        return self.particles.kind == WALL

    def kernel_gradient(self) -> np.ndarray:
        """F_ij = (1/(h r)) dW/dR of every neighbour pair (cached)."""
        if self.kgf is None:
            self.kgf = kernel_gradient_factor(self.nl, self.scene.kernel)
        return self.kgf

    def kernel_sums(self) -> tuple[np.ndarray, np.ndarray]:
        """(grad C, div r) of every particle over fluid and wall particles (cached)."""
        if self._sums is None:
            ps = self.particles
            self._sums = kernel_sums(self.nl, ps.volume, self.scene.kernel,
                                     kgf=self.kernel_gradient())  # fmt: skip
        return self._sums

    def velocity_gradient(self) -> np.ndarray:
        """(n, d, d), [i, a, b] = d u_b / d x_a at t^n from the pair weights (cached)."""
        if self._grad_u is None:
            self._grad_u = difference_gradient(self.nl, self.weights, self.u, self.particles.volume)
        return self._grad_u

    def least_squares(self) -> tuple[np.ndarray, np.ndarray]:
        """(weights (nnz, d + 1), degenerate (n,)) of the least-squares quadratic fit on
        the fluid rows (:func:`isph.operators.least_squares_weights`; gradient columns,
        then the Laplacian), cached; a degenerate row (spray) has zero weights."""
        if self._ls is None:
            bad = np.zeros(self.particles.n, dtype=np.bool_)
            w = least_squares_weights(self.nl, self.particles.volume, self.scene.kernel,
                                      rows=self.fluid, degenerate=bad)  # fmt: skip
            self._ls = (w, bad)
        return self._ls

    def mirrored(self, u: np.ndarray) -> np.ndarray:
        """`u` (n, d) with the wall particles' no-slip ghost velocities, the wall
        velocity being u's own wall entries (:func:`isph.flow.walls.ghost_velocities`)."""
        return ghost_velocities(u, self.space.ghost, self.space.wall_weight, self.wall,
                                self.space.slip)  # fmt: skip

    def first_moments(self) -> np.ndarray:
        """(n, d, d) first moments M1 of the pair weights (:func:`~.weights.first_moments`);
        the identity off the fluid and on particles with fewer than ``MIN_NEIGHBOURS``."""
        if self._moments is None:
            m = first_moments(self.nl, self.weights, self.particles.volume)
            few = ~self.fluid | (self.nl.counts() < MIN_NEIGHBOURS[self.dim])
            m[few] = np.eye(self.dim)
            self._moments = m
        return self._moments

    def surface_neighbours(self) -> np.ndarray:
        """(n,) the free-surface particles inside each support (cached; ask once
        ``surface_mask`` is set)."""
        if self._surface_count is None:
            ones = np.ones(self.nl.nnz)
            self._surface_count = apply_weights(self.nl, ones, self.surface_mask.astype(float))
        return self._surface_count

    def near_surface(self) -> np.ndarray:
        """Particles with a free-surface particle inside their support."""
        return self.surface_neighbours() > 0
