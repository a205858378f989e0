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

from .device import quiet_warp as _quiet_warp  # noqa: E402

_quiet_warp()

from .builder import SceneBuilder  # noqa: E402
from .errors import SceneError, SimulationError, WarpdemError  # noqa: E402
from .model import Model  # noqa: E402
from .simulation import Simulation, Totals  # noqa: E402

__all__ = ["Model", "SceneBuilder", "SceneError", "Simulation", "SimulationError", "Totals", "WarpdemError"]
