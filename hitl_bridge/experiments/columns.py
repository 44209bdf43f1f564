"""The columns of a run's log (``log.csv``), in order, units in the names: one list for the
run, its log, the streamed journal and the scenario check of the log's memory."""

from __future__ import annotations

#: Columns of the run log, in order (units in the names).
COLUMNS: tuple[str, ...] = (
    "t_s",
    "roll_deg", "pitch_deg", "yaw_deg",
    "roll_ref_deg", "pitch_ref_deg", "yaw_ref_deg",
    "roll_est_deg", "pitch_est_deg", "yaw_est_deg",
    "p_deg_s", "q_deg_s", "r_deg_s",
    "north_m", "east_m", "down_m", "altitude_m",
    "vn_m_s", "ve_m_s", "vd_m_s",
    "north_est_m", "east_est_m", "down_est_m",
    "airspeed_m_s", "airspeed_est_m_s", "alpha_deg", "beta_deg",
    "vtol_state", "mission_phase", "armed", "landed", "on_ground",
    "throttle_1", "throttle_2", "throttle_3", "throttle_4", "throttle_pusher",
    "aileron_deg", "ruddervator_right_deg", "ruddervator_left_deg",
    "moment_cmd_x_n_m", "moment_cmd_y_n_m", "moment_cmd_z_n_m",
    "thrust_rw_cmd_n", "thrust_fw_cmd_n", "allocator_saturated", "q_bar_pa",
    "thrust_1_n", "thrust_2_n", "thrust_3_n", "thrust_4_n", "thrust_pusher_n",
    "wind_n_m_s", "wind_e_m_s", "wind_d_m_s",
    "battery_v", "battery_a", "battery_remaining",
)
COL = {name: i for i, name in enumerate(COLUMNS)}
