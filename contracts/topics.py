"""Names and payload shapes of everything the ground station publishes and records.

One module so the Zenoh bus, the MCAP recorder, ``mission.listen``, ``mission.analyze`` and
``mission.replay`` cannot drift apart. Payloads are JSON objects (``allow_nan=False``); every
one carries ``t`` = sim time in seconds. Positions are ENU metres from the scenario home
(``e_m``, ``n_m``, ``u_m``), lat/lon only where named ``lat_deg``/``lon_deg``.

Zenoh key                         MCAP topic                   payload (fields)
--------------------------------  ---------------------------  ---------------------------------------------
firefight/vehicle/<sysid>/state   /vehicle/<sysid>/state       VEHICLE_STATE
(none)                            /vehicle/<sysid>/location    foxglove.LocationFix (see LOCATION_FIX_SCHEMA)
firefight/tracks                  /tracks                      TRACKS
firefight/decision                /decision                    DECISION
firefight/tasks/<sysid>           /tasks/<sysid>               TASK
firefight/summary                 /summary                     SUMMARY
firefight/truth/fires             /truth/fires                 TRUTH_FIRES   (referee, SITL only)
firefight/truth/events            /truth/events                TRUTH_EVENT   (referee, SITL only)
(none)                            /mavlink/in/<sysid>          MAVLINK_RECORD (vehicle -> ground station)
(none)                            /mavlink/out/<sysid>         MAVLINK_RECORD (ground station -> vehicle)
(none)                            /map/tracks, /map/truth/fires, /map/tasks, /map/reachable, /map/sweep
                                                               foxglove.GeoJSON (mission.map_layers; the
                                                               /map/truth/ layer from the referee, SITL only)
(none)                            /scene, /tf                  foxglove.SceneUpdate, foxglove.FrameTransforms

VEHICLE_STATE: t, sysid, kind ("scout"|"tanker"), mode (ArduPilot mode name), custom_mode, armed,
    lat_deg, lon_deg, alt_amsl_m, e_m, n_m, u_m, ve_m_s, vn_m_s, vu_m_s, heading_deg,
    battery_pct, mission_seq, mission_count, landed (bool), link_ok (bool)
TRACKS: t, tracks: [ {id, e_m, n_m, ve_m_s, vn_m_s, cov_en_m2 [4, row-major 2x2], r, u, theta_rad,
    intensity_kw_m, confirmed, hits, last_seen_t} ]
DECISION: t, scout (sysid), action ("explore"|"exploit"), track_id (int|null), policy (str),
    q_values ([float]|null), n_options, tanker (sysid|null), t_ub_s (float|null), teb ([float]),
    guarantee (float|null), n_points, cut_reason (str|null), latency_ms,
    stage ("choose"|"dispatch"), queue_ms (choose only).
    Two stages: "choose" is the policy's explore/exploit choice when a scout becomes idle (one per
    idle event; tanker/t_ub_s null; latency_ms = idle telemetry -> command sent, queue_ms its wait
    in the ground station's queue). "dispatch" follows an exploit once the scout has observed the
    fire: the planner's answer (tanker, t_ub_s, teb, n_points; tanker null when nobody could
    serve; latency_ms = planning time). Count decisions on "choose" records only.
TASK: t, tanker, task_id, status ("planned"|"uploaded"|"flying"|"drop"|"done"|"aborted"),
    points: [ {e_m, n_m, track_ids, arrival_bound_s, teb, expected_arrival_s, heading_rad} ], t_ub_s,
    guarantee, dispatched_t, scout, track_ids, drops_done,
    plus for "drop": drop_e_m, drop_n_m, heading_deg: the tanker's last reported position (GLOBAL_POSITION_INT)
    when the ground station saw the release (MISSION_CURRENT/ITEM_REACHED past the servo item): up to a
    telemetry period or more off the release, and NOT the footprint; release_e_m, release_n_m,
    release_t_s: the release point, that report moved along its velocity onto the release waypoint's
    finish line (where the autopilot releases); footprint_e_m, footprint_n_m, footprint_heading_deg:
    the retardant line's estimated centre and direction (release + throw along the ground track,
    models.aircraft.drop_footprint) - the field to test fires against the drop_length_m x drop_width_m box;
    for "done": service_time_s (dispatch -> last release); for an "aborted" task ended early by the
    ground station (its tanker lost or sent home): reason and reopened_track_ids (re-planned); a
    sortie ended before its last drop because every fire still to drop on was seen to go out:
    reason "targets out" (on "done" with the drops made, or "aborted" with none)
LINK (firefight/link): t, sysid, kind, status ("lost" | "back"), reason (why lost: "no heartbeat", "system_status
    EMERGENCY", "battery failed", "statustext: ...", "disarmed in flight", ...; null for "back"),
    since_t (its last HEARTBEAT for a "no heartbeat" loss, the loss time for a reported failure,
    the time it was declared lost for "back"); the core's view on sim time: no HEARTBEAT for
    mission.vehicle_state.HEARTBEAT_TIMEOUT_S while other vehicles' messages advance the clock.
SUMMARY: t, scenario, policy, seed, time_to_find_all_s, time_to_extinguish_all_s, discounted_reward,
    sorties, drops, t_ub_coverage, drop_accuracy, decision_latency_p50_ms, decision_latency_p99_ms,
    fires_total, fires_out, finished (bool), reason,
    plus service_minus_t_ub_median_s, t_ub_sorties (the finished sorties with a drop that
    t_ub_coverage is over), decisions, explore, exploit, detections, truth_samples,
    vehicles_lost, vehicles_back, reassignments (lost vehicles: docs/GROUND_STATION.md),
    stage_resends, takeoff_retries, clock_jumps_dropped (docs/RELIABILITY.md), scout_battery_swaps
    (scouts sent home on a short battery that took off again with a new one: docs/GROUND_STATION.md),
    during_service ("explore"|"hold": the ground station's ``--during-service``), drops_skipped
    (planned drops not flown because the team had seen their fires go out: mission/tankers.py)

MCAP log_time = publish_time = the payload's ``t`` (sim time) in ns.
TRUTH_FIRES: t, n_alive, n_born, n_out, fires: [ {id, e_m, n_m, ve_m_s, vn_m_s, intensity_kw_m,
    initial_intensity_kw_m, r, u, theta_rad, parent} ]
TRUTH_EVENT: t, kind ("ignite"|"out"|"drop"|"all_found"|"all_out"), spot_id, detail, intensity_kw_m
    (models.world.FireEvent as is). detail: ignite "initial" | "spotting:<parent spot id>"; out
    "retardant" (a drop put it out) | "decay" (natural burn-out); drop "c=<coefficient>". intensity_kw_m:
    ignite the initial intensity I0; out, drop the intensity after the event. The reward
    (models.reward.truth_history) reads parent, I0 and cause from these fields.
MAVLINK_RECORD: t, sysid, compid, msgid, type (e.g. "HEARTBEAT"), fields (dict from to_dict()),
    raw_b64 (the packet bytes, base64)
"""

from __future__ import annotations

__all__ = [
    "ZENOH_PREFIX",
    "key_vehicle_state",
    "key_tasks",
    "KEY_TRACKS",
    "KEY_DECISION",
    "KEY_SUMMARY",
    "KEY_LINK",
    "KEY_TRUTH_FIRES",
    "KEY_TRUTH_EVENTS",
    "KEY_TRUTH_ALL",
    "topic_vehicle_state",
    "topic_location",
    "topic_tasks",
    "topic_mavlink",
    "TOPIC_TRACKS",
    "TOPIC_DECISION",
    "TOPIC_SUMMARY",
    "TOPIC_TRUTH_FIRES",
    "TOPIC_TRUTH_EVENTS",
    "TOPIC_MAP_TRACKS",
    "TOPIC_MAP_TRUTH_FIRES",
    "TOPIC_MAP_TASKS",
    "TOPIC_MAP_REACHABLE",
    "TOPIC_MAP_SWEEP",
    "TOPIC_SCENE",
    "TOPIC_TF",
    "LOCATION_FIX_SCHEMA",
    "zenoh_key_to_topic",
]

ZENOH_PREFIX = "firefight"
KEY_TRACKS = "firefight/tracks"
KEY_DECISION = "firefight/decision"
KEY_SUMMARY = "firefight/summary"
KEY_LINK = "firefight/link"
KEY_TRUTH_FIRES = "firefight/truth/fires"
KEY_TRUTH_EVENTS = "firefight/truth/events"
KEY_TRUTH_ALL = "firefight/truth/**"

TOPIC_TRACKS = "/tracks"
TOPIC_DECISION = "/decision"
TOPIC_SUMMARY = "/summary"
TOPIC_TRUTH_FIRES = "/truth/fires"
TOPIC_TRUTH_EVENTS = "/truth/events"
# Foxglove layers derived from the payloads above (log and live only, no Zenoh key): mission.map_layers
TOPIC_MAP_TRACKS = "/map/tracks"
TOPIC_MAP_TRUTH_FIRES = "/map/truth/fires"
TOPIC_MAP_TASKS = "/map/tasks"
TOPIC_MAP_REACHABLE = "/map/reachable"
TOPIC_MAP_SWEEP = "/map/sweep"
TOPIC_SCENE = "/scene"
TOPIC_TF = "/tf"


def key_vehicle_state(sysid: int) -> str:
    return f"firefight/vehicle/{int(sysid)}/state"


def key_tasks(sysid: int) -> str:
    return f"firefight/tasks/{int(sysid)}"


def topic_vehicle_state(sysid: int) -> str:
    return f"/vehicle/{int(sysid)}/state"


def topic_location(sysid: int) -> str:
    return f"/vehicle/{int(sysid)}/location"


def topic_tasks(sysid: int) -> str:
    return f"/tasks/{int(sysid)}"


def topic_mavlink(direction: str, sysid: int) -> str:
    if direction not in ("in", "out"):
        raise ValueError(f"direction must be 'in' or 'out', got {direction!r}")
    return f"/mavlink/{direction}/{int(sysid)}"


def zenoh_key_to_topic(key: str) -> str:
    """The MCAP topic recording a Zenoh key (``firefight/a/b`` -> ``/a/b``)."""
    if not key.startswith(ZENOH_PREFIX + "/"):
        raise ValueError(f"not a firefight key: {key!r}")
    return key[len(ZENOH_PREFIX):]


#: JSON schema of foxglove.LocationFix, as Foxglove reads it from a jsonschema channel.
LOCATION_FIX_SCHEMA = {
    "title": "foxglove.LocationFix",
    "type": "object",
    "properties": {
        "timestamp": {
            "type": "object",
            "properties": {"sec": {"type": "integer"}, "nsec": {"type": "integer"}},
        },
        "frame_id": {"type": "string"},
        "latitude": {"type": "number"},
        "longitude": {"type": "number"},
        "altitude": {"type": "number"},
        "position_covariance": {"type": "array", "items": {"type": "number"}, "minItems": 9, "maxItems": 9},
        "position_covariance_type": {"type": "integer"},
    },
}
