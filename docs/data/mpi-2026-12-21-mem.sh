#!/usr/bin/env bash
# Needs: cargo build --release --example render; cargo build --release -p fiat-mpi --features mpi --example mpi_render
# Memory per rank: scene 2 at default settings on 1, 2 and 4 ranks: the field slice (stats)
# and each rank's peak resident size (/usr/bin/time %M, KiB).
set -u
cd "$(dirname "$0")/../.."
export OMPI_ALLOW_RUN_AS_ROOT=1 OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1
out=${OUT:-/tmp/fiat-mpi-mem}; mkdir -p $out
M=$PWD/target/release/examples/mpi_render
for s in ${SCENES:-scene2}; do
for n in 1 2 4; do
  rm -f $out/$s-n$n-rank*
  mpirun --oversubscribe --bind-to none -np $n sh -c "/usr/bin/time -f '%M' -o $out/$s-n$n-rank\$OMPI_COMM_WORLD_RANK.rss $M --scene $s --threads 1 --width 16 --height 16 --out $out/$s-n$n.png --stats $out/$s-n$n.json" > /dev/null 2>&1
  echo "$s n=$n: rss KiB $(cat $out/$s-n$n-rank*.rss | tr '\n' ' ') field/rank $(python3 -c "import json; d=json.load(open('$out/$s-n$n.json')); print(d['field_bytes_per_rank'], d['light_field_bytes'], 'bytes/bal', round(d['bytes_exchanged']/d['balances']), 'coll/bal', round(d['collectives']/d['balances'],2), 'solve', round(d['seconds_solve'],2), 'coll s', [round(x,2) for x in d['seconds_in_collectives']])")"
done
done
