"""Serialisation cost of the per-step traffic message (the layout choice in the README)."""

import statistics
import time

NAME = 'interfaces-serialize'
DESCRIPTION = 'rclpy (de)serialisation time of uam_interfaces/Traffic for 250..5000 aircraft'


def run(quick):
    import numpy as np
    from rclpy.serialization import deserialize_message, serialize_message

    from uam_interfaces.msg import Traffic

    sizes = [250, 1000] if quick else [250, 1000, 5000]
    records = []
    for n in sizes:
        msg = Traffic()
        msg.step = 1
        msg.aircraft_ids = np.arange(n, dtype=np.uint32).tolist()
        msg.positions = np.random.default_rng(0).uniform(0, 1000, 3 * n).tolist()
        msg.velocities = np.random.default_rng(1).uniform(-20, 20, 3 * n).tolist()
        msg.region_ids = np.zeros(n, dtype=np.int32).tolist()
        ser, de = [], []
        for _ in range(5 if quick else 20):
            t0 = time.perf_counter()
            data = serialize_message(msg)
            t1 = time.perf_counter()
            deserialize_message(data, Traffic)
            t2 = time.perf_counter()
            ser.append((t1 - t0) * 1e3)
            de.append((t2 - t1) * 1e3)
        records.append({'n_aircraft': n, 'bytes': len(data),
                        'serialize_ms': statistics.median(ser),
                        'deserialize_ms': statistics.median(de)})
    return records
