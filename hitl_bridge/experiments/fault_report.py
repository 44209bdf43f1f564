"""The ``faults`` section of a run's summary: each fault, its times and how the vehicle reacted.

Everything is measured on the plant's truth (the run log's true columns), from the fault's start:
altitude lost (start altitude minus the lowest altitude before touchdown or the end), the time to
touchdown and the vertical speed there, the largest roll and pitch, the VTOL state changes, and
the stand-in's failsafes (their time and delay after the fault). PX4 runs have no stand-in, so
there only the plant's side is reported.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

import numpy as np

from hitl_bridge.autopilot.guidance import VtolState

if TYPE_CHECKING:
    from hitl_bridge.autopilot.autopilot import StandInAutopilot
    from hitl_bridge.sim.plant import Plant


def _state_name(v: float) -> str:
    try:
        return VtolState(int(v)).name
    except ValueError:
        return str(v)


def reaction(log: dict[str, np.ndarray], t0_s: float) -> dict[str, Any]:
    """The vehicle's reaction from ``t0_s`` on the logged truth (columns of the run log)."""
    t = log["t_s"]
    after = t >= t0_s
    if not np.any(after):
        return {}
    i0 = int(np.argmax(after))
    alt = log["altitude_m"]
    ground = log["on_ground"] > 0.5
    td = np.nonzero(ground[i0:])[0]
    touchdown = i0 + int(td[0]) if td.size and not ground[i0] else None
    stop = touchdown if touchdown is not None else len(t)
    window = slice(i0, max(stop, i0 + 1))
    out: dict[str, Any] = {
        "altitude_at_start_m": float(alt[i0]),
        "altitude_lost_m": float(alt[i0] - np.min(alt[window])),
        "max_roll_deg": float(np.max(np.abs(log["roll_deg"][window]))),
        "max_pitch_deg": float(np.max(np.abs(log["pitch_deg"][window]))),
        "touchdown_s": None if touchdown is None else float(t[touchdown]),
        "time_to_touchdown_s": None if touchdown is None else float(t[touchdown] - t[i0]),
        "touchdown_vertical_speed_m_s": (None if touchdown is None
                                         else float(log["vd_m_s"][max(touchdown - 1, i0)])),
        "min_airspeed_m_s": float(np.min(log["airspeed_m_s"][window])),
        "max_airspeed_m_s": float(np.max(log["airspeed_m_s"][window])),
    }
    state = log["vtol_state"][i0:]
    changes = np.nonzero(np.diff(state) != 0)[0]
    out["vtol_state_changes"] = [{"t_s": float(t[i0 + k + 1]),
                                  "state": _state_name(float(state[k + 1]))} for k in changes]
    return out


def fault_section(plant: Plant, autopilot: StandInAutopilot,
                  log: dict[str, np.ndarray]) -> dict[str, Any] | None:
    """The summary's ``faults`` section, or None when the run had no fault and no failsafe
    fired (a failsafe without a plant fault is reported too: it is a false alarm)."""
    faults = getattr(plant, "faults", None)
    fs_events = list(getattr(getattr(autopilot, "failsafe", None), "events", []))
    if faults is None:
        return None if not fs_events else {"faults": [], "log": [], "failsafes": fs_events}
    items = []
    for f in faults.faults:
        starts = [e for e in faults.events if e["event"] == "start"
                  and e["fault"] == f.spec.describe()]
        entry: dict[str, Any] = {**f.spec.as_dict(), "source": f.source,
                                 "started_s": f.started_s, "ended_s": f.ended_s}
        if f.started_s is None and starts:
            entry["started_s"] = starts[-1]["t_s"]
        t0 = entry["started_s"]
        if t0 is not None and math.isfinite(t0):
            r = reaction(log, float(t0))
            r["failsafes"] = [{**e, "delay_s": e["t_s"] - t0} for e in fs_events
                              if e["t_s"] >= t0]
            entry["reaction"] = r
        items.append(entry)
    return {"faults": items, "log": list(faults.events), "failsafes": fs_events}
