"""The deployment benchmarks' pure parts (hetuav_ros/bench/swarm.py): pairing free with
lockstep per seed and the side-by-side transport table."""

from hetuav_ros.bench.swarm import TRANSPORTS, free_vs_lockstep, transport_table


def row(seed, mode, makespan, label="ros2"):
    return {"seed": seed, "mode": mode, "makespan": makespan, "success_rate": 1.0, "label": label, "n": 9,
            "scenario": "S1", "mission_complete": True, "discovery_from_launch_s": 1.5, "discovery_world_s": 1.25,
            "uav_rss_mb": {"median": 80.0, "max": 81.0}, "uav_pss_mb": {"median": 40.0, "max": 41.0},
            "latency_free_to_received_ms": {"median": 2.0, "p99": 9.0, "after_start": {"median": 1.0, "p99": 3.0}},
            "ticket_round_trip_ms": None, "mission_wall_s": 4.0, "load_average_1min": {"before": 1.0, "after": 2.0}}


def test_free_vs_lockstep_pairs_seeds_with_both_modes():
    rows = [row(0, "lockstep", 20.0), row(0, "free", 21.0), row(1, "lockstep", 10.0)]
    assert free_vs_lockstep(rows) == [{"seed": 0, "makespan_lockstep": 20.0, "makespan_free": 21.0,
                                       "relative_difference": 0.05, "success_lockstep": 1.0, "success_free": 1.0}]


def test_transport_table_has_a_column_per_transport():
    rows = [row(0, "lockstep", 20.0, "ros2"), row(0, "lockstep", 20.0, "zenoh")]
    text = transport_table(rows, ["zenoh", "ros2", "mixed"])
    assert "| measure | zenoh | ros2 |" in text and "| free -> world received, p50 / p99 (ms) | 2 / 9 | 2 / 9 |" in text
    assert set(TRANSPORTS) >= {"zenoh", "zenoh-router", "ros2", "ros2-server", "mixed"}
