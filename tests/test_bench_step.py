"""``isph bench step --checkpoint``: the steps timed are those of the restored run.

No timing is asserted: the row's particles, time and iterations are compared
with the checkpoint and with the same steps of a run restored independently.
"""

from __future__ import annotations

import numpy as np

from isph.apps.cli import main as isph_main
from isph.apps.scenes import cavity
from isph.flow.driver import Driver
from isph.flow.run_output import CHECKPOINTS, RunOutput, load_simulation
from isph.flow.simulation import Simulation
from isph.io.checkpoint import latest_checkpoint, load_meta


def test_a_checkpoint_bench_times_the_steps_of_the_restored_run(tmp_path):
    scene = cavity.make_scene(16, 100.0, 0.3)
    run_dir = tmp_path / "cavity_run"
    cavity_sim = Simulation(scene)
    Driver(cavity_sim, RunOutput(run_dir, 0.0, 0.3), progress=False).run()
    path = latest_checkpoint(run_dir / CHECKPOINTS)
    meta = load_meta(path)
    assert meta["t"] == cavity_sim.t and meta["steps"] == cavity_sim.steps
    table = tmp_path / "step.txt"
    argv = ["bench", "step", "--checkpoint", str(path), "--warmup", "1", "--steps", "5",
            "--out", str(table)]  # fmt: skip
    assert isph_main(argv) == 0
    lines = table.read_text().splitlines()
    assert f"t = {meta['t']:g}, step {meta['steps']}" in lines[2]
    cells = lines[3].split()
    assert cells[0] == "cavity_run" and int(cells[2]) == int(cavity_sim.particles.fluid.sum())
    # the same steps, restored on their own (5 of them: the median is one of them)
    again = load_simulation(path, cavity.make_scene(16, 100.0, 1.0))  # past the run's end
    iterations = [again.step().iterations for _ in range(6)][1:]
    assert float(cells[lines[0].split().index("iters")]) == np.median(iterations)
    assert again.steps == meta["steps"] + 6
