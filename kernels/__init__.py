"""Warp device code of warpdem, one module per pipeline stage.

Installed and imported as ``warpdem.kernels`` (a setuptools package-dir mapping from the
repository's top-level ``kernels/`` folder); never import it as a top-level ``kernels``.

Stages of one time step, in order (see ``warpdem.engine.simulation``):

1. ``wall_motion``     - poses of the kinematically driven walls at the force-evaluation time.
2. ``gear5`` / ``verlet`` / ``euler`` ``*_predict`` - the state at which forces are evaluated
   (only for the first step of a run of steps: every corrector writes the next prediction).
3. ``list_check``      - whether anything moved half the skin since the last build; when it did
   (decided on the device, ``wp.capture_if``), a rebuild of the half Verlet lists:
   ``history_stash`` (the touching contacts kept), ``cells`` (the cell list), ``pair_list``
   (the rows, each contact's spring taken back from the stash).
4. ``contact_forces``  - contact forces and torques with persistent tangential history.
5. ``*_correct``       - integrator update of the dynamic state (periodic wrap included) and the
   next step's prediction.
6. ``clock``           - simulated time and step counter, kept on the device.

Between runs of steps, every ``sort_interval`` steps: ``reorder`` - the particles reordered by
grid cell, the contact history re-keyed (``warpdem.engine.reorder``).

Conventions (``tests/test_kernel_conventions.py`` checks the first three on the source):

* Every kernel lists its arguments in a fixed order: model arrays and structs, inputs
  (``*_in``), scalars, outputs. An array a kernel or function writes — an element assigned, an
  atomic, or handed to a function's ``*_out`` parameter — is named ``*_out``, also when it is
  read as well (an in-place update); an array named ``*_out`` is written; read-only arrays
  never end in ``_out``.
* Array types are subscripts (``wp.array[wp.vec3]``); every module turns adjoints off
  (``wp.set_module_options({"enable_backward": False})``: nothing differentiates).
* Recurring argument groups are structs the host makes once: ``periodic.PeriodicBox``
  (``Model.periodic``), ``wall_sphere_cells.WallSpheres`` (``Model.wall_spheres``),
  ``contact_law.PairTable`` (``Model.pairs``), ``cells.CellGrid`` (``NeighborList.grid``).
* Variants of one kernel are generated from one source (``contact_forces.particle_contact_kernel``
  per set of contact laws and with or without its wall-sphere loop, ``wp.static`` branches),
  never copied; each such variant is a module of its own (``module="unique"``), so that a scene
  compiles the variants it runs and no others.
* Every kernel returns at once when the device-side status says the run halted (see
  ``status``), so a frame of substeps can run as one CUDA graph and be checked once.
"""
