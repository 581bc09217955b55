"""Loads a spark-dsg JSON file with the real spark-dsg library and compares what it holds with
the file's own records: nodes per layer and partition, edges inside layers and between them.

Run by scripts/spark-dsg-check (which makes the venv); exits non-zero on any difference.
"""

import collections
import json
import sys

import spark_dsg


def file_counts(path):
    with open(path) as handle:
        record = json.load(handle)
    layer_of = {}
    nodes = collections.Counter()
    for node in record["nodes"]:
        key = (node["layer"], node.get("partition", 0))
        layer_of[node["id"]] = key
        nodes[key] += 1
    edges = collections.Counter()
    for edge in record["edges"]:
        a, b = layer_of[edge["source"]], layer_of[edge["target"]]
        edges["intralayer" if a == b else "interlayer"] += 1
    return nodes, edges


def library_counts(path):
    graph = spark_dsg.DynamicSceneGraph.load(path)
    nodes = collections.Counter()
    intralayer = 0
    for layer in graph.layers:
        key = (layer.id, 0)
        nodes[key] += layer.num_nodes()
        intralayer += layer.num_edges()
    for layer in getattr(graph, "layer_partitions", []):
        key = (layer.id, layer.partition if hasattr(layer, "partition") else 0)
        nodes[key] += layer.num_nodes()
        intralayer += layer.num_edges()
    interlayer = sum(1 for _ in graph.interlayer_edges)
    edges = collections.Counter(intralayer=intralayer, interlayer=interlayer)
    totals = (graph.num_nodes(), graph.num_edges())
    return +nodes, edges, totals


def main(path):
    want_nodes, want_edges = file_counts(path)
    got_nodes, got_edges, (total_nodes, total_edges) = library_counts(path)
    print(f"spark_dsg {getattr(spark_dsg, '__version__', '?')} loaded {path}")
    print(f"{'':24}{'in the file':>12}{'spark_dsg':>12}")
    rows = [(f"nodes of layer {layer}.{part}", want_nodes[(layer, part)], got_nodes[(layer, part)])
            for layer, part in sorted(set(want_nodes) | set(got_nodes))]
    rows += [(f"{kind} edges", want_edges[kind], got_edges[kind])
             for kind in ("intralayer", "interlayer")]
    rows += [("nodes", sum(want_nodes.values()), total_nodes),
             ("edges", sum(want_edges.values()), total_edges)]
    differ = 0
    for name, want, got in rows:
        mark = "" if want == got else "  <- differs"
        differ += want != got
        print(f"{name:24}{want:>12}{got:>12}{mark}")
    print("same counts" if differ == 0 else f"{differ} counts differ")
    return 1 if differ else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1]))
