"""Session 10: median wall time of opening a rosbag2 bag with rosbags (metadata.yaml parsed by
ruamel.yaml; with ruamel.yaml.clib installed it parses in C). Usage: python open_time.py BAG"""
import statistics
import sys
import time

from rosbags.rosbag2 import Reader

times = []
for _ in range(20):
    t = time.perf_counter()
    reader = Reader(sys.argv[1])
    reader.open()
    reader.close()
    times.append(time.perf_counter() - t)
print(f"open median {1000 * statistics.median(times):.1f} ms")
