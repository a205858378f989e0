"""warpdem: discrete element method for granular spheres on NVIDIA Warp (CPU and CUDA).

    import warpdem as wd
    b = wd.SceneBuilder(gravity=(0, 0, -9.81))
    b.add_material("glass", density=2500, normal_stiffness=1e5, restitution=0.9, friction=0.5)
    b.add_particle("glass", radius=0.005, position=(0, 0, 0.02))
    b.add_plane(point=(0, 0, 0), normal=(0, 0, 1), material="glass")
    sim = wd.Simulation(b.finalize("auto"))
    sim.step(1000)
    print(sim.measure())
"""

__version__ = "0.1.0"

from warpdem.engine.device import quiet_warp as _quiet_warp  # noqa: E402

_quiet_warp()

from warpdem.engine.model import Model  # noqa: E402
from warpdem.engine.simulation import Simulation, Totals  # noqa: E402
from warpdem.errors import SceneError, SimulationError, WarpdemError  # noqa: E402
from warpdem.run.runner import Run, RunInterrupted, RunResult  # noqa: E402
from warpdem.run.flow_writers import FlowBooks  # noqa: E402
from warpdem.run.stages import Rotate, RunFor, Settle, Stage, Steady  # noqa: E402
from warpdem.run.writers import (Checkpoints, EnergyCsv, Plots, StateFile, Summary, UsdTrajectory,  # noqa: E402
                                 VtkSeries, Writer)
from warpdem.scene.builder import SceneBuilder  # noqa: E402
from warpdem.scene.drum import DrumSpec, Species  # noqa: E402
from warpdem.scene.file import load_scene  # noqa: E402

__all__ = ["Checkpoints", "DrumSpec", "EnergyCsv", "FlowBooks", "Model", "Plots", "Rotate", "Run", "RunFor",
           "RunInterrupted", "RunResult", "SceneBuilder", "SceneError", "Settle", "Simulation", "SimulationError",
           "Species", "Stage", "StateFile", "Steady", "Summary", "Totals", "UsdTrajectory", "VtkSeries", "WarpdemError",
           "Writer", "load_scene"]
