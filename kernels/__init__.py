"""Warp device code of warpdem, one module per pipeline stage.

Installed and imported as ``warpdem.kernels`` (a setuptools package-dir mapping from the
repository's top-level ``kernels/`` folder); never import it as a top-level ``kernels``.

Stages of one time step, in order (see ``warpdem.engine.simulation``):

1. ``wall_motion``     - poses of the kinematically driven walls at the force-evaluation time.
2. ``gear5`` / ``verlet`` / ``euler`` ``*_predict`` - the state at which forces are evaluated
   (only for the first step of a run of steps: every corrector writes the next prediction).
3. ``neighbor_list``   - the displacement checks, and a rebuild of the half Verlet lists when one
   fires (decided on the device, ``wp.capture_if``).
4. ``contact_forces``  - contact forces and torques with persistent tangential history.
5. ``*_correct``       - integrator update of the dynamic state (periodic wrap included) and the
   next step's prediction.
6. ``clock``           - simulated time and step counter, kept on the device.

Between runs of steps, every ``sort_interval`` steps: ``reorder`` - the particles reordered by
grid cell, the contact history re-keyed (``warpdem.engine.reorder``).

Every kernel lists its arguments in a fixed order: model arrays, inputs (``_in``), scalars,
outputs (``_out``). Every kernel returns at once when the device-side status says the run
halted (see ``status``), so a frame of substeps can run as one CUDA graph and be checked once.
"""
