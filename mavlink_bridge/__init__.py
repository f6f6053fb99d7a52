"""ebca.mavlink_bridge: stream the follower's plan to PX4 (offboard) or ArduPilot (guided).

Modules, one job each: ``mav`` (MAVLink 2 selected before pymavlink loads; ids and
heartbeat), ``frames`` (ENU <-> NED, the only place), ``setpoint`` (type masks, the
SET_POSITION_TARGET_LOCAL_NED packet, validity), ``px4`` / ``ardupilot`` (each autopilot's
rules), ``dynamics`` (the built-in vehicle's motion model), ``sitl`` (the built-in
vehicle), ``stream`` (the real-time setpoint loop with the hold), ``monitor`` (runtime
monitor and fallback), ``mission`` (the closed loop), ``tlog``, ``signing``, ``cli``.
"""
