"""Flying a shipped policy on a real flight controller: MAVLink offboard control (docs/deploy.md).

``frames`` converts MAVLink's NED/FRD to our ENU/FLU and back, ``thrust`` maps the policy's
collective thrust to PX4's normalised thrust, ``node`` is the real-time fly loop (I/O behind the
small :class:`~stabletracker.deploy.node.Link` interface), ``mavlink`` its pymavlink link,
``vehicle`` our simulator as a stand-in MAVLink vehicle (not PX4), ``log`` the per-cycle log.
This package sits at the evaluation/report level: it imports task, dynamics, evaluation and
export; nothing below imports it.
"""
