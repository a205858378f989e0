# How the bed turns with the drum in a kiln run's final state (docs/validation.md, section 7, "turning"):
#   python docs/studies/kiln/cpu_sweep/bed_turning.py RUN_DIR/state.npz drum.rpm=40 drum.inclination=5 [more overrides]
# the scene is scenes/rotary_kiln.toml with the point's overrides (tools/kiln_study.py records the same as bed_motion).
import sys

import numpy as np
from warpdem.scene.file import load_scene
state_path, overrides = sys.argv[1], sys.argv[2:]
scene = load_scene("scenes/rotary_kiln.toml", overrides=overrides)
spec = scene.drum.spec
s = np.load(state_path)
x, v, r = s['position'], s['velocity'], s['radius']
a = spec.axis; c = spec.center
rel = x - c
along = rel @ a
radial = rel - np.outer(along, a)
dist = np.linalg.norm(radial, axis=1)
omega = spec.angular_speed * a
rigid = np.cross(omega, radial)
speed_rigid = np.linalg.norm(rigid, axis=1)
tdir = rigid / np.maximum(speed_rigid[:, None], 1e-12)
vt = np.sum(v * tdir, axis=1)
ratio = vt / speed_rigid
d = 2 * r.max()
inner = (np.abs(along) < 0.5 * spec.length - 3 * d)
print("R", spec.radius, "d", d, "grains", len(x), "middle", inner.sum())
for lo, hi in ((0, 1), (1, 2), (2, 3), (3, 5)):
    sel = inner & (spec.radius - dist >= lo * d) & (spec.radius - dist < hi * d)
    print(f"  {lo}-{hi} d from the wall: {sel.sum()} grains, v_t / (omega r): median {np.median(ratio[sel]):.3f}")
passive = inner & (vt > 0)
print(f"  grains moving with the drum (v_t > 0): {passive.sum()}, their angular speed / the drum's: "
      f"{np.sum(vt[passive] * dist[passive]) / np.sum(speed_rigid[passive] * dist[passive]):.3f} (weighted by r^2)")
