#!/usr/bin/env bash
# Re-make every speed figure the README quotes, into docs/bench/ (run on a quiet machine:
# nothing else running; each JSON records the CPU, its ISA and the library versions).
#
#   benchmarks/record.sh [OUT_DIR]        # default docs/bench
#
# "plain" runs cap PyTorch's oneDNN at AVX-512 (ONEDNN_MAX_CPU_ISA=AVX512_CORE: no AMX, no
# AVX-512 BF16), which is what a CPU without AMX runs; ONNX Runtime's fp32 kernels use no AMX
# either way. On a CPU without AMX both runs measure the same thing.
set -euo pipefail
cd "$(dirname "$0")/.."
out=${1:-docs/bench}
mkdir -p "$out"
mtrmap=${MTRMAP:-.venv/bin/mtrmap}
python=${PYTHON:-.venv/bin/python}
$mtrmap bench --json "$out/bench.json" | tee "$out/bench.txt"
ONEDNN_MAX_CPU_ISA=AVX512_CORE $mtrmap bench --json "$out/bench_plain.json" | tee "$out/bench_plain.txt"
$python benchmarks/student_frontier.py --json "$out/frontier.json" | tee "$out/frontier.txt"
ONEDNN_MAX_CPU_ISA=AVX512_CORE $python benchmarks/student_frontier.py \
    --json "$out/frontier_plain.json" | tee "$out/frontier_plain.txt"
$python benchmarks/rolling_map.py --json "$out/rolling.json" | tee "$out/rolling.txt"
$python benchmarks/rolling_map.py --speed-mps 0 --json "$out/rolling_standing.json" \
    | tee "$out/rolling_standing.txt"
