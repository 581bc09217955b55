#!/usr/bin/env bash
# Installs the Python peers of `spade-bench --suite peers` (networkx, rustworkx, python-igraph)
# into a git-ignored venv, .venv-peers/ at the repository root. `spade-bench` finds it there
# (or wherever SPADE_PEERS_PYTHON points) and skips the Python peers with a message without it.
set -euo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
venv="$root/.venv-peers"
python="${PYTHON:-python3.11}"
if [ ! -x "$venv/bin/python" ]; then
    "$python" -m venv "$venv"
fi
"$venv/bin/python" -m pip install --quiet --upgrade pip
"$venv/bin/python" -m pip install --quiet "networkx>=3.2" "rustworkx>=0.15" "igraph>=0.11"
"$venv/bin/python" -c 'import networkx, rustworkx, igraph; print("peers venv ready:", networkx.__version__, rustworkx.__version__, igraph.__version__)'
