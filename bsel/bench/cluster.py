"""A sweep on a Ray cluster of one node against the same sweep on two nodes (``ray start``, on this machine).

Each cluster is started with Ray's own ``ray start`` (:class:`bsel.ray_cluster.LocalCluster`), ``cpus`` CPUs per
node, and runs the same candidates (uniform constant fractions on B_SF, ``days`` days from 01-10) through
:func:`bsel.validation.candidates.simulate_candidates` with its address, as ``--ray-address`` does. Prints the
wall time of each sweep (cluster start-up excluded), the speed-up, the CPU, then one JSON line.
"""

from __future__ import annotations

import json
import time

from bsel.buildings import get_building
from bsel.provenance import cpu_model
from bsel.ray_cluster import LocalCluster
from bsel.selection import Assignment
from bsel.selection.assignment import fixed_id
from bsel.validation.candidates import simulate_candidates


def main(runs: int = 8, days: int = 2, cpus: int = 1, building: str = "B_SF") -> dict:
    spec = get_building(building)
    zones = spec.load().zone_names
    fractions = [round(0.2 + 0.05 * i, 2) for i in range(runs)]
    assignments = {f"u{f:.2f}": Assignment({z: fixed_id(f) for z in zones}) for f in fractions}
    walls: dict[int, float] = {}
    energy: dict[int, dict[str, float]] = {}
    for nodes in (1, 2):
        with LocalCluster(nodes=nodes, cpus_per_node=cpus) as cluster:
            t0 = time.perf_counter()
            out = simulate_candidates(spec, "01-10", days, assignments=assignments, ray_address=cluster.address)
            walls[nodes] = time.perf_counter() - t0
        energy[nodes] = {k: v.kpis["total_kwh"] for k, v in out.items()}
        print(f"{nodes} node(s) x {cpus} CPU: {runs} runs of {days} days in {walls[nodes]:.1f} s", flush=True)
    same = all(abs(energy[1][k] - energy[2][k]) <= 1e-9 * abs(energy[1][k]) for k in energy[1])
    result = {
        "building": building,
        "runs": runs,
        "days": days,
        "cpus_per_node": cpus,
        "one_node_s": round(walls[1], 2),
        "two_nodes_s": round(walls[2], 2),
        "speedup": round(walls[1] / walls[2], 2),
        "same_results": same,
        "cpu": cpu_model(),
    }
    print(f"speed-up on 2 nodes: {result['speedup']:.2f}x (same results: {same}); CPU {cpu_model()}")
    print(json.dumps(result))
    return result
