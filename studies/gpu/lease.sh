#!/bin/bash
# One GPU lease, run from the repository root on the device machine (see BENCHMARKS.md, "GPU recipe").
# Usage: studies/gpu/lease.sh STEP   (STEP = matvec | voronoi | mikado | solver | probe | next); results under $OUT/STEP.
set -u
SELF=$(readlink -f "$0")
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
  # the fifth session's plan in one call (≈ 8.5 min): blocked device setup, device sweep update, split rows,
  # float32 coarse factor, the size sweep with device factors, Mikado with one BLAS thread per GenEO worker
  next)    cd .. && T=110 bash "$SELF" voronoi --variants box300-ov3-devfactor,box300-ov3-devfactor-c32 --no-host \
             --row-splits 1 4
           T=150 bash "$SELF" solver --only schwarz_device --only-options factor_on=device
           T=250 bash "$SELF" mikado --variants geneo-box1300-ov4.5-devfactor --no-host --no-sweep-update \
             --row-splits 1 4 ;;
  *) echo "unknown step $step"; exit 2 ;;
esac
