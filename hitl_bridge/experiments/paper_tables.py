"""The paper's Tables 2-7 as data (Chen et al., Drones 2025, 9, 232), transcribed once.

``TABLES[n]`` is one table: its caption, the scenario it is flown in, and its rows
``(state, metric) -> {controller: value}``. States are the attitude axes ("roll", "pitch",
"yaw" for the paper's φ, θ, ψ); metrics are ``overshoot_pct`` (% of the step),
``settling_time_s`` (s), ``rmse_deg`` (deg) and ``ise_deg2_s`` (deg²·s). Controllers use the
registry names. The order of the three controllers by a row's value (smaller is better) is
the claim :mod:`hitl_bridge.experiments.reproduce` checks.
"""

from __future__ import annotations

from dataclasses import dataclass

CONTROLLERS: tuple[str, ...] = ("ndi", "ftdo-ntsmc", "fxtdo-fxtismc")
#: how the paper labels them
CONTROLLER_LABELS = {"ndi": "NDI", "ftdo-ntsmc": "FTDO-NTSMC", "fxtdo-fxtismc": "FxTDO-FxTISMC"}
STATE_LABELS = {"roll": "φ", "pitch": "θ", "yaw": "ψ"}
METRIC_LABELS = {
    "overshoot_pct": "overshoot (%)",
    "settling_time_s": "settling time (s)",
    "rmse_deg": "RMSE (deg)",
    "ise_deg2_s": "ISE (deg²·s)",
}

Row = dict[str, float]  # controller -> value


@dataclass(frozen=True)
class PaperTable:
    number: int
    caption: str
    scenario: str  #: configs/scenarios/<scenario>.yaml
    rows: dict[tuple[str, str], Row]  #: (state, metric) -> controller -> value


def _row(ndi: float, ftdo: float, fxt: float) -> Row:
    return {"ndi": ndi, "ftdo-ntsmc": ftdo, "fxtdo-fxtismc": fxt}


TABLES: dict[int, PaperTable] = {
    2: PaperTable(2, "Step tracking without disturbance in the RW mode", "step_rw_clean", {
        ("roll", "overshoot_pct"): _row(3.99, 4.14, 1.03),
        ("roll", "settling_time_s"): _row(0.4680, 0.5440, 0.4600),
        ("pitch", "overshoot_pct"): _row(3.53, 5.72, 0.61),
        ("pitch", "settling_time_s"): _row(0.4640, 0.6400, 0.4160),
        ("yaw", "overshoot_pct"): _row(4.35, 1.92, 0.40),
        ("yaw", "settling_time_s"): _row(0.4560, 0.4160, 0.4200),
    }),
    3: PaperTable(3, "Step tracking without disturbance in the FW mode", "step_fw_clean", {
        ("roll", "overshoot_pct"): _row(5.77, 6.13, 4.18),
        ("roll", "settling_time_s"): _row(0.7040, 1.4800, 0.1680),
        ("pitch", "overshoot_pct"): _row(4.64, 4.77, 4.10),
        ("pitch", "settling_time_s"): _row(0.4160, 0.8080, 0.1320),
        ("yaw", "rmse_deg"): _row(0.2485, 0.0163, 0.0084),
        ("yaw", "ise_deg2_s"): _row(0.6174, 0.0027, 0.0007),
    }),
    4: PaperTable(4, "Step tracking with disturbance in the RW mode", "step_rw_disturbed", {
        ("roll", "rmse_deg"): _row(0.7232, 0.4710, 0.4503),
        ("roll", "ise_deg2_s"): _row(5.2296, 2.2187, 2.0273),
        ("pitch", "rmse_deg"): _row(0.9162, 0.5080, 0.4456),
        ("pitch", "ise_deg2_s"): _row(8.3944, 2.5801, 1.9858),
        ("yaw", "rmse_deg"): _row(0.5310, 0.4526, 0.4500),
        ("yaw", "ise_deg2_s"): _row(2.8201, 2.0487, 2.0251),
    }),
    5: PaperTable(5, "Step tracking with disturbances in the FW mode", "step_fw_disturbed", {
        ("roll", "rmse_deg"): _row(0.7192, 0.3385, 0.2636),
        ("roll", "ise_deg2_s"): _row(5.1720, 1.1460, 0.6949),
        ("pitch", "rmse_deg"): _row(0.9097, 0.6236, 0.2656),
        ("pitch", "ise_deg2_s"): _row(8.2763, 3.8887, 0.7055),
        ("yaw", "rmse_deg"): _row(0.2647, 0.4065, 0.0632),
        ("yaw", "ise_deg2_s"): _row(0.7009, 1.6521, 0.0399),
    }),
    6: PaperTable(6, "Full-mode simulation", "full_mission", {
        ("roll", "rmse_deg"): _row(0.1702, 0.0222, 0.0065),
        ("roll", "ise_deg2_s"): _row(7.8806, 0.1345, 0.0116),
        ("pitch", "rmse_deg"): _row(0.1183, 0.1040, 0.1007),
        ("pitch", "ise_deg2_s"): _row(3.8057, 2.9415, 2.7569),
        ("yaw", "rmse_deg"): _row(0.2551, 0.0011, 0.0007),
        ("yaw", "ise_deg2_s"): _row(17.7029, 0.0003, 0.0001),
    }),
    7: PaperTable(7, "Full-mode HITL experiments", "hitl_mission", {
        ("roll", "rmse_deg"): _row(0.7873, 1.5398, 0.2981),
        ("roll", "ise_deg2_s"): _row(167.3412, 640.1369, 23.9954),
        ("pitch", "rmse_deg"): _row(0.7652, 1.5442, 0.3304),
        ("pitch", "ise_deg2_s"): _row(158.1108, 643.8275, 29.4829),
        ("yaw", "rmse_deg"): _row(0.5511, 0.3151, 0.1083),
        ("yaw", "ise_deg2_s"): _row(82.0099, 26.8139, 3.1687),
    }),
}

#: Section 4.2: the full mission's transitions
PAPER_TRANSITIONS = {
    "forward_duration_s": 3.456,
    "backward_duration_s": 35.044,
    "altitude_change_max_m": 1.0,  #: "within 1 m" during the transitions
}
