#!/usr/bin/env python3
"""Python peers of `spade-bench --suite peers`: point-to-point Dijkstra in networkx, rustworkx
and python-igraph on the graph spade exported.

    peers.py EDGES QUERIES REPETITIONS

EDGES: one undirected edge a line (parallel edges already merged into the cheapest), `tail head weight` (node indexes 0..n-1, weight in metres).
QUERIES: one query a line, `source target`. Prints one JSON document on stdout:
{"python": ..., "peers": [{"name", "version", "call", "build_s", "costs", "samples_s"}]}.

What is timed: the one library call per query (`time.perf_counter` around it), so Python's call
overhead and the conversion of the result are included; building the graph is timed apart
(`build_s`) and excluded. Each query runs once to warm up, then REPETITIONS times. A library
that does not import is reported with its error and skipped.
"""

import json
import sys
import time


def read_edges(path):
    tails, heads, weights = [], [], []
    nodes = 0
    with open(path) as f:
        for line in f:
            a, b, w = line.split()
            a, b = int(a), int(b)
            tails.append(a)
            heads.append(b)
            weights.append(float(w))
            nodes = max(nodes, a + 1, b + 1)
    return nodes, tails, heads, weights


def read_queries(path):
    with open(path) as f:
        return [tuple(int(x) for x in line.split()) for line in f if line.strip()]


def run(name, version, call, build, query, queries, repetitions):
    started = time.perf_counter()
    graph = build()
    build_s = time.perf_counter() - started
    costs, samples = [], []
    for source, target in queries:
        cost = query(graph, source, target)  # warm-up
        costs.append(cost)
        for _ in range(repetitions):
            started = time.perf_counter()
            again = query(graph, source, target)
            samples.append(time.perf_counter() - started)
            if again != cost:
                raise RuntimeError(f"{name} answered {again} then {cost}")
    return {
        "name": name,
        "version": version,
        "call": call,
        "build_s": build_s,
        "costs": costs,
        "samples_s": samples,
    }


def main():
    edges_path, queries_path, repetitions = sys.argv[1], sys.argv[2], int(sys.argv[3])
    nodes, tails, heads, weights = read_edges(edges_path)
    queries = read_queries(queries_path)
    report = {"python": sys.version.split()[0], "peers": [], "skipped": []}

    try:
        import rustworkx as rx

        def build_rx():
            graph = rx.PyGraph(multigraph=True)
            graph.add_nodes_from(range(nodes))
            graph.add_edges_from(list(zip(tails, heads, weights)))
            return graph

        def query_rx(graph, source, target):
            lengths = rx.graph_dijkstra_shortest_path_lengths(
                graph, source, edge_cost_fn=float, goal=target
            )
            return lengths[target]

        report["peers"].append(
            run(
                "rustworkx",
                rx.__version__,
                "graph_dijkstra_shortest_path_lengths(g, s, edge_cost_fn=float, goal=t)",
                build_rx,
                query_rx,
                queries,
                repetitions,
            )
        )
    except ImportError as error:
        report["skipped"].append({"name": "rustworkx", "reason": str(error)})

    try:
        import igraph

        def build_ig():
            graph = igraph.Graph(n=nodes, edges=list(zip(tails, heads)), directed=False)
            graph.es["weight"] = weights
            return graph

        def query_ig(graph, source, target):
            return graph.distances(source=source, target=target, weights="weight")[0][0]

        report["peers"].append(
            run(
                "python-igraph",
                igraph.__version__,
                'distances(source=s, target=t, weights="weight")',
                build_ig,
                query_ig,
                queries,
                repetitions,
            )
        )
    except ImportError as error:
        report["skipped"].append({"name": "python-igraph", "reason": str(error)})

    try:
        import networkx as nx

        def build_nx():
            graph = nx.Graph()
            graph.add_nodes_from(range(nodes))
            graph.add_weighted_edges_from(zip(tails, heads, weights))
            return graph

        def query_nx(graph, source, target):
            return nx.dijkstra_path_length(graph, source, target, weight="weight")

        report["peers"].append(
            run(
                "networkx",
                nx.__version__,
                'dijkstra_path_length(g, s, t, weight="weight")',
                build_nx,
                query_nx,
                queries,
                repetitions,
            )
        )
    except ImportError as error:
        report["skipped"].append({"name": "networkx", "reason": str(error)})

    json.dump(report, sys.stdout)


if __name__ == "__main__":
    main()
