#!/bin/bash
# One GPU lease, run from the repository root on the device machine (see BENCHMARKS.md, "GPU recipe").
# Usage: studies/gpu/lease.sh STEP   (STEP = matvec | voronoi | mikado | solver | probe); results under $OUT/STEP.
set -u
test -d /tmp/gw/warp || { echo "warp not unpacked in /tmp/gw"; exit 3; }
export PYTHONPATH=/tmp/gw:$PWD PYTHONUNBUFFERED=1 WARP_CACHE_PATH=/tmp/wc
ln -sfn ../kernels warpfibre/kernels   # warpfibre is not installed there: the kernels subpackage by symlink
cd studies
nvidia-smi --query-gpu=name,memory.total,clocks.max.sm --format=csv > "$OUT/nvidia-smi.csv" 2>&1
python3 -c "import numpy as np, time, os; a = np.random.rand(4000, 4000); t = time.perf_counter(); a @ a; \
print('host dgemm GFLOPS', round(2 * 4000**3 / (time.perf_counter() - t) / 1e9), 'cpus', os.cpu_count())" \
  > "$OUT/host.txt" 2>&1
step=$1; shift
case $step in
  matvec)  timeout "${T:-300}" python3 bench_matvec.py --device cuda:0 --out "$OUT/matvec" "$@" ;;
  voronoi) timeout "${T:-540}" python3 bench_gpu_schwarz.py --device cuda:0 --cases voronoi --out "$OUT/voronoi" "$@" ;;
  mikado)  timeout "${T:-540}" python3 bench_gpu_schwarz.py --device cuda:0 --cases mikado --out "$OUT/mikado" "$@" ;;
  solver)  timeout "${T:-540}" python3 bench_solver.py --device cuda:0 --parts sizes --sizes 1e4 3e4 1e5 3e5 --repeat 3 \
             --out "$OUT/solver" "$@" ;;
  probe)   timeout "${T:-540}" python3 gpu_probe.py --device cuda:0 --out "$OUT/probe" "$@" ;;
  *) echo "unknown step $step"; exit 2 ;;
esac
