#!/bin/bash
# old and new at the same time, one per core (cores swapped every round): both see the machine's drift alike
for r in 1 2 3 4; do
  for cfg in "0.32 cylinder gear5 2.5e-5" "0.32 spheres gear5 2.5e-5" "0.32 cylinder verlet 2.5e-5"; do
    if [ $((r % 2)) = 1 ]; then co=0; cn=1; else co=1; cn=0; fi
    taskset -c $co /tmp/venv_old/bin/python /tmp/proto/ab_step2.py /tmp/old_main $cfg > /tmp/proto/o.txt 2>/dev/null &
    taskset -c $cn /work/main/.venv/bin/python /tmp/proto/ab_step2.py /work/main $cfg > /tmp/proto/n.txt 2>/dev/null &
    wait
    echo "$r old $(cat /tmp/proto/o.txt)"; echo "$r new $(cat /tmp/proto/n.txt)"
  done
done
