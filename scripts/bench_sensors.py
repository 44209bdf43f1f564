"""Print the average cost of SensorSuite.sample per physics tick (and of WindModel.step)."""

from __future__ import annotations

from hitl_bridge.bench.sim_io import bench_sensors, bench_wind

if __name__ == "__main__":
    for key, value in {**bench_sensors(), **bench_wind()}.items():
        print(f"{key:32s} {value:.3g}")
