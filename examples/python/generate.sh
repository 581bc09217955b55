#!/bin/sh
# Generates the Python stubs of the spade.v1 protos into ./gen (run from anywhere).
# google/rpc/status.proto is not generated: grpcio-status brings google.rpc.status_pb2.
set -e
cd "$(dirname "$0")"
PY="${PYTHON:-.venv/bin/python}"
rm -rf gen && mkdir gen
"$PY" -m grpc_tools.protoc -I ../../proto --python_out=gen --pyi_out=gen --grpc_python_out=gen \
  ../../proto/spade/v1/*.proto
echo "stubs generated in $(pwd)/gen"
