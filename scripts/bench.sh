#!/usr/bin/env bash
# Every benchmark in one go: installs the Python peers' venv if it is missing (skipped with a
# message when PyPI is unreachable), builds the release binary and runs `spade-bench`, writing
# report.json, summary.md, the SVG plots, replanning.json and grpc.json into results/<folder>.
#   scripts/bench.sh [--quick] [--out DIR] [--suite SUITE]
set -euo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
cd "$root"
if [ ! -x .venv-peers/bin/python ]; then
    scripts/peers-venv.sh || echo "bench.sh: no Python peers venv; the Python peers will be skipped" >&2
fi
args=("$@")
if [[ " ${args[*]-} " != *" --out "* ]]; then
    args+=(--out "results/bench-$(date -u +%Y-%m-%d)")
fi
cargo build --release -p spade-bench
exec target/release/spade-bench "${args[@]}"
