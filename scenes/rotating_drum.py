"""scenes/rotating_drum.toml as a Python script: the same drum, stages and writers, bitwise the same run."""
import warpdem as wd

b = wd.SceneBuilder(gravity=(0.0, 0.0, -9.81))
b.add_material("glass", density=2500.0, normal_stiffness=1e3, poisson_ratio=0.25, restitution=0.7, friction=0.5)
b.add_material("steel", density=7800.0, normal_stiffness=1e3, poisson_ratio=0.3, restitution=0.7, friction=0.6)
b.add_drum(wd.DrumSpec(radius=0.04, length=0.02, rpm=30.0, material="steel", wall_sphere_radius=0.002,
                       fill_fraction=0.35, species=[wd.Species("glass 4 mm", 0.004, material="glass", color="orange")],
                       seed=7))
sim = wd.Simulation(b.finalize("auto"), integrator="gear5", min_steps_per_contact=20)
run = wd.Run(sim, stages=[wd.Settle(relative_kinetic_energy_below=1e-3, min_duration=0.2, max_duration=1.5),
                          wd.Rotate(revolutions=2)],
             writers=[wd.EnergyCsv(every=0.01), wd.StateFile(), wd.Summary(), wd.Plots(), wd.UsdTrajectory(fps=25),
                      wd.Checkpoints(every_seconds=300)])
run.execute("runs/rotating_drum_py")
