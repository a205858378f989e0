"""How the bed turns with the drum in a kiln run's final state (docs/validation.md, section 7, "turning"):

    python docs/studies/kiln/cpu_sweep/bed_turning.py RUN_DIR/state.npz drum.rpm=40 drum.inclination=5 [more overrides]

The drum is scenes/rotary_kiln.toml's with the point's overrides; the numbers are
``warpdem.analysis.kiln.bed_turning`` (tools/kiln_study.py records the same as bed_motion).
"""
import sys

import numpy as np

from warpdem.analysis.kiln import bed_turning
from warpdem.scene.file import load_scene

state_path, overrides = sys.argv[1], sys.argv[2:]
spec = load_scene("scenes/rotary_kiln.toml", overrides=overrides).drum.spec
state = np.load(state_path)
turning = bed_turning(state["position"], state["velocity"], state["radius"], spec.center, spec.axis, spec.radius,
                      spec.length, spec.angular_speed)
for k, ratio in enumerate(turning["speed_over_drum_by_layer"]):
    print(f"  {k}-{k + 1} d from the wall: v_t / (omega r): median {ratio:.3f}")
print(f"  grains moving with the drum: their angular speed / the drum's: {turning['turning_with_drum']:.3f}")
