import sys, runpy, warp as wp
flags = sys.argv[1]
wp.config.cpu_compiler_flags = wp.config.cpu_compiler_flags + " " + flags if flags else wp.config.cpu_compiler_flags
import os
if flags: wp.config.kernel_cache_dir = "/tmp/kc_" + "".join(c for c in flags if c.isalnum())
print("flags:", wp.config.cpu_compiler_flags)
sys.argv = sys.argv[2:]
runpy.run_path(sys.argv[0], run_name="__main__")
