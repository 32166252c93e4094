#!/bin/bash
# usage: thr.sh OBJ THREADS TAG
cd /work/main
o=demos/objects
negs=""
for n in cable cow cube marker phone hand_only; do [ $n != $1 ] && negs="$negs --negative $o/$n.mp4"; done
s=$(date +%s.%N)
OMP_NUM_THREADS=$2 MKL_NUM_THREADS=$2 .venv/bin/lfd-nemo train -q --positive $o/$1.mp4 $negs -o /work/study/s22/$3_$1.pt
e=$(date +%s.%N)
echo "$3 $1 threads=$2 $(echo "$e - $s" | bc) s" >> /work/study/s22/times.txt
