#!/bin/bash
# The issue-16 fault table: one ballplate-demo run per fault (4 nominal balls of 10 s each),
# summaries in OUT/<fault>.json, exit codes in OUT/codes.txt; then the table:
#   benchmarks/fault_table.sh /tmp/faults && python benchmarks/fault_table.py /tmp/faults
set -u
OUT=${1:?usage: fault_table.sh OUT_DIR}
mkdir -p "$OUT"
DEMO="nice -n 5 ballplate-demo --episodes 4 --scenarios nominal --seed 3 --no-compare-sim"
run() { name=$1; shift; $DEMO --out "$OUT/$name" --json "$OUT/$name.json" "$@" \
          > "$OUT/$name.log" 2>&1; echo "$name $?" >> "$OUT/codes.txt"; }
: > "$OUT/codes.txt"
uptime >> "$OUT/codes.txt"
run none
run corrupt1 --corrupt-rate 0.01
run corrupt5 --corrupt-rate 0.05
run stall02 --stall-at 8 --stall-for 0.2
run stall1 --stall-at 8 --stall-for 1.0
run reset --reset-at 8
run kill --kill-device-at 15
uptime >> "$OUT/codes.txt"
