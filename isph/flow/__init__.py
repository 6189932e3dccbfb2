"""The simulator: incompressible flow on particles, built on :mod:`isph.poisson`.

In data-flow order: :mod:`.scene` (what a case declares, checked before a run),
:mod:`.physics` (the terms a scene names, nothing else), :mod:`.walls` (wall
particles, their no-slip ghost velocities), :mod:`.build` (the particles of a
scene), :mod:`.projection` (one time step: pair operators, the exact projection,
the pressure solve), :mod:`.simulation` (the time loop and its records,
:mod:`.records`), :mod:`.invariants` (the debug checks after every step),
:mod:`.driver` (a run with output, retries and checkpoints) and :mod:`.summary`
(what a run did, cost and measured).  What a run writes is :mod:`isph.io`.
"""
