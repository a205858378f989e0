import sys, time
root = sys.argv[1]
sys.path.insert(0, root); sys.path.insert(0, root + "/tools"); sys.path.insert(0, root + "/tools/peers")
import warp as wp
wp.config.kernel_cache_dir = sys.argv[2]
import compare_lammps as c
for integ in ("gear5", "verlet"):
    row, sim = c.warpdem_rate(0.32, integ, 200, 1000)
    print(sys.argv[3], integ, "%.4g" % row["particle_steps_per_second"], flush=True)
