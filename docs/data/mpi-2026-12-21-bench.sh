#!/usr/bin/env bash
# Needs: cargo build --release --example render; cargo build --release -p fiat-mpi --features mpi --example mpi_render
# Interleaved runs: DirectionOwnership (render) at 1 and 2 threads against mpi_render at 1 and
# 2 ranks (one thread each for the solve; shading on rank 0 with --threads as given).
set -u
cd "$(dirname "$0")/../.."
export OMPI_ALLOW_RUN_AS_ROOT=1 OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1
out=${OUT:-/tmp/fiat-mpi-bench}; mkdir -p $out
R=target/release/examples/render
M=target/release/examples/mpi_render
scenes=${SCENES:-"scene2a scene2 scene1"}
reps=${REPS:-3}
for rep in $(seq 1 $reps); do
  for s in $scenes; do
    for t in 1 2; do
      /usr/bin/time -f "%e %M" -o $out/do-$s-t$t-$rep.time $R --scene $s --strategy direction-ownership --threads $t --width 16 --height 16 --out $out/do-$s-t$t.png --stats $out/do-$s-t$t-$rep.json > /dev/null 2>&1
      mpirun --oversubscribe --bind-to none -np $t /usr/bin/time -f "%e %M" -a -o $out/mpi-$s-n$t-$rep.time $M --scene $s --threads $t --width 16 --height 16 --out $out/mpi-$s-n$t.png --stats $out/mpi-$s-n$t-$rep.json > /dev/null 2>&1
      echo "$rep $s $t done $(date +%T)"
    done
  done
done
